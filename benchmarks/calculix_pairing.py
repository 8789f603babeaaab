"""Replay ccx's node-to-surface pairing on the converged increments of a CalculiX run.

    python benchmarks/calculix_pairing.py DIR/calculix/ER30.inp [--increments 0 11 16]

ccx's log gives only the total number of contact elements per iteration.  This reads the deck
(nodes, rigid bodies, contact pairs, pressure tables) and the .dat (pose markers), moves every
slave node and master face with its bone, and counts per master surface: slave nodes whose
projection falls inside the master and that carry pressure (overclosure past their table's
zero part), and nodes that would carry pressure against the plane of the nearest master face but
whose projection falls off the master's boundary edge (ccx gives those no contact element: their
force vanishes when they are paired again).  It is how the session-6 diagnosis of the refined
ER30 was made (docs/validation.md, "session 6").  Per surface it also sums the normal force the
paired loaded nodes carry (table pressure at their overclosure x the node's share of its slave
faces' area) and the force the off-edge ones would carry against the nearest face's plane: the
share of a joint's load ccx is missing (docs/validation.md, "Session 8").
"""
from __future__ import annotations

import argparse
import re
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from backends.calculix.results import read_dat  # noqa: E402
from backends.calculix.tractions import FACE_CORNERS  # noqa: E402


def parse_deck(text: str) -> dict:
    d = dict(nodes={}, elems={}, elsets={}, nsets={}, surfaces={}, pairs=[], rigid=[], onset={}, tables={})
    mode, cur, inter, table = None, None, None, []
    for ln in text.splitlines():
        if ln.startswith("**"):
            continue
        if ln.startswith("*"):
            if mode == "table" and inter:
                d["onset"][inter] = max((x for p, x in table if p == 0.0), default=0.0)
                d["tables"][inter] = np.array(sorted((x, p) for p, x in table)).T  # (overclosure, pressure)
            kw, mode = ln.upper(), None
            name = re.search(r"(?:ELSET|NSET|NAME)=(\w+)", ln)
            if kw.startswith("*NODE") and not kw.startswith(("*NODE PRINT", "*NODE FILE")):
                mode = "node"
            elif kw.startswith(("*ELEMENT", "*ELSET")):
                cur, mode = name.group(1), "elset"
                d["elsets"].setdefault(cur, [])
                mode = "elem" if kw.startswith("*ELEMENT") else "elset"
            elif kw.startswith("*NSET"):
                cur, mode = name.group(1), "nset"
                d["nsets"].setdefault(cur, [])
            elif kw.startswith("*SURFACE INTERACTION"):
                inter, table = name.group(1), []
            elif kw.startswith("*SURFACE BEHAVIOR"):
                mode = "table"
            elif kw.startswith("*SURFACE,"):
                cur, mode = name.group(1), "surf"
                d["surfaces"][cur] = []
            elif kw.startswith("*CONTACT PAIR"):
                mode, cur = "pair", re.search(r"INTERACTION=(\w+)", ln).group(1)
            elif kw.startswith("*RIGID BODY"):
                d["rigid"].append(re.search(r"NSET=(\w+)", ln).group(1))
            continue
        p = [x.strip() for x in ln.split(",") if x.strip()]
        if mode == "node":
            d["nodes"][int(p[0])] = np.array([float(x) for x in p[1:4]])
        elif mode == "elem":
            d["elems"][int(p[0])] = [int(x) for x in p[1:]]
            d["elsets"][cur].append(int(p[0]))
        elif mode == "elset":
            d["elsets"][cur] += [int(x) for x in p]
        elif mode == "nset":
            d["nsets"][cur] += [int(x) for x in p]
        elif mode == "surf":
            d["surfaces"][cur].append((p[0], p[1]))
        elif mode == "table":
            table.append((float(p[0]), float(p[1])))
        elif mode == "pair":
            d["pairs"].append((p[0], p[1], cur))
    return d


def faces(d, surf) -> np.ndarray:
    """(m, 3) node ids of an element surface (C3D6 S1 bottom, S2 top; C3D4 S1), ordered so that the
    right-hand normal is ccx's outward one (tractions.FACE_CORNERS)."""
    out = []
    for es, f in d["surfaces"][surf]:
        for e in d["elsets"][es]:
            c = d["elems"][e]
            out.append([c[k] for k in FACE_CORNERS[len(c), f]])
    return np.array(out)


def rigid_motion(d, markers, inc):
    X = np.array([d["nodes"][k] for k in markers])
    x = X + np.array([inc.u.get(k, np.zeros(3)) for k in markers])
    A = np.column_stack([X[1] - X[0], X[2] - X[0], np.cross(X[1] - X[0], X[2] - X[0])])
    B = np.column_stack([x[1] - x[0], x[2] - x[0], np.cross(x[1] - x[0], x[2] - x[0])])
    R = B @ np.linalg.inv(A)
    return R, x[0] - R @ X[0]


def projected(p, tri, tree):
    """(face index, overclosure) of p on the first of the 10 nearest faces whose prism contains it."""
    for t in tree.query(p, k=min(10, len(tri)))[1]:
        a, b, c = tri[t]
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n)
        w = p - a
        den = np.dot(np.cross(b - a, c - a), n)
        u, v = np.dot(np.cross(w, c - a), n) / den, np.dot(np.cross(b - a, w), n) / den
        if u >= -1e-6 and v >= -1e-6 and u + v <= 1 + 1e-6:
            return t, -np.dot(w, n)
    return None, None


def replay(d, incs, which):
    pose = d["nsets"]["POSE"]
    markers = {s: pose[3 * i:3 * i + 3] for i, s in enumerate(d["rigid"])}
    bone_of = {n: s for s in d["rigid"] for n in d["nsets"][s]}
    by_master: dict[str, list] = {}
    for slave, master, inter in d["pairs"]:
        by_master.setdefault(master, []).append((slave, d["onset"].get(inter, 0.0), d["tables"].get(inter)))
    for master, slaves in by_master.items():
        mt = faces(d, master)
        edges = Counter(tuple(sorted((int(t[i]), int(t[(i + 1) % 3])))) for t in mt for i in range(3))
        boundary = {e for e, c in edges.items() if c == 1}
        onset, table, area = {}, {}, Counter()
        for slave, on, tab in slaves:
            sf = faces(d, slave)
            for tri_ids in sf:
                a, b, c = (d["nodes"][int(k)] for k in tri_ids)
                for k in tri_ids:
                    area[int(k)] += np.linalg.norm(np.cross(b - a, c - a)) / 6.0
            for n in np.unique(sf):
                onset[int(n)], table[int(n)] = on, tab
        sn = np.array(sorted(onset))
        mb, sb = bone_of[int(mt[0, 0])], bone_of[int(sn[0])]
        print(f"master {master} ({mb}): {len(mt)} faces; {len(sn)} slave nodes of {sb} in {len(slaves)} pairs")
        for ii in which:
            inc = incs[ii]
            Rm, pm = rigid_motion(d, markers[mb], inc)
            Rs, ps = rigid_motion(d, markers[sb], inc)
            tri = np.array([d["nodes"][k] for k in mt.ravel()]).reshape(-1, 3, 3) @ Rm.T + pm
            pts = np.array([d["nodes"][k] for k in sn]) @ Rs.T + ps
            near = cKDTree(tri.mean(axis=1)).query(pts, k=8)[1]
            inside = loaded = off_edge = 0
            force = {"paired": 0.0, "off": 0.0}

            def pressure(node, over):
                tab = table[node]
                return float(np.interp(over, tab[0], tab[1])) if tab is not None else 0.0
            for j, p in enumerate(pts):
                found, plane_over, best = False, None, (np.inf, False)
                for t in near[j]:
                    a, b, c = tri[t]
                    n = np.cross(b - a, c - a)
                    n /= np.linalg.norm(n)
                    w = p - a
                    u = np.dot(np.cross(w, c - a), n) / np.dot(np.cross(b - a, c - a), n)
                    v = np.dot(np.cross(b - a, w), n) / np.dot(np.cross(b - a, c - a), n)
                    over = -np.dot(w, n)
                    if plane_over is None:
                        plane_over = over
                    if u >= -1e-6 and v >= -1e-6 and u + v <= 1 + 1e-6:
                        found = True
                        inside += over > 0
                        loaded += over > onset[int(sn[j])]
                        force["paired"] += pressure(int(sn[j]), over) * area[int(sn[j])]
                        break
                    for i0, i1 in ((0, 1), (1, 2), (2, 0)):
                        e = tri[t][i1] - tri[t][i0]
                        s = np.clip(np.dot(p - tri[t][i0], e) / np.dot(e, e), 0.0, 1.0)
                        dist = np.linalg.norm(p - tri[t][i0] - s * e)
                        if dist < best[0]:
                            best = (dist, tuple(sorted((int(mt[t][i0]), int(mt[t][i1])))) in boundary)
                if not found and best[1] and plane_over > onset[int(sn[j])]:
                    off_edge += 1
                    force["off"] += pressure(int(sn[j]), plane_over) * area[int(sn[j])]
            print(f"  increment {ii} (time {inc.time:.4f}): paired {inside}, carrying pressure {loaded}, "
                  f"off the master's edge but past their pressure onset {off_edge}; normal force "
                  f"{force['paired']:.1f} N paired, {force['off']:.1f} N off the edge")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("deck", type=Path)
    ap.add_argument("--increments", type=int, nargs="*", help="converged increments (default: every 4th)")
    args = ap.parse_args(argv)
    text = args.deck.read_text()
    d = parse_deck(text)
    lead = 1 if "** settle:" in text else 0
    incs = read_dat(args.deck.with_suffix(".dat"), lead)
    which = args.increments if args.increments else list(range(0, len(incs), 4))
    replay(d, incs, [i for i in which if i < len(incs)])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


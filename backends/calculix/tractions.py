"""What friction carries in a ccx run, per contact, from ccx's contact tractions (CSTR).

A deck written with `export_deck(..., contact_print=True)` makes ccx print, per contact element
and converged increment, the slave node, its pressure and its two tangential tractions in ccx's
local directions on the master face (springforc_n2f): t1 = e1 - n_x n normalised (e3 - n_z n
when n is within 0.1 deg of e1), t2 = n x t1, n the unit normal of the master face under the
node, out of the master body.  `friction_by_contact` rebuilds n from the deck's master shells
at the increment's bone poses (the .dat's markers): a node's friction force is
-(tau1 t1 + tau2 t2) x its area (ccx prints the element's internal force), its normal force
p x area along n.  benchmarks/calculix_friction.py prints the table; the static driver's
counterpart is benchmarks/static_friction.py.
"""
from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from backends.calculix.results import fortran_float

_BONE = re.compile(r"^\*\* bone (\S+) \(part (\d+)\): reference node (\d+) at \(([^)]*)\), rotation node (\d+), "
                   r"pose markers (\d+)-(\d+)")
_CONTACT = re.compile(r"^\*\* contact (\S+): (\S+) ")
# corners of a surface face, in the order whose right-hand normal is ccx's outward one for the deck's
# masters: C3D6 S1 (the inner triangle), S2 (the top one); C3D4 S1 (nodes 1 2 3, node 4 on its right-hand
# side, so the outward normal is that of 1 3 2)
FACE_CORNERS = {(6, "S1"): (0, 1, 2), (6, "S2"): (3, 4, 5), (4, "S1"): (0, 2, 1)}


@dataclass
class Pair:
    contact: str
    slave: str  # surface names
    master: str
    mu: float


@dataclass
class Deck:
    xyz: dict[int, np.ndarray] = field(default_factory=dict)
    wedges: dict[int, tuple[int, ...]] = field(default_factory=dict)
    elsets: dict[str, list[int]] = field(default_factory=dict)
    surfaces: dict[str, tuple[str, str]] = field(default_factory=dict)  # name -> (elset, face)
    pairs: list[Pair] = field(default_factory=list)
    bones: dict[str, tuple[int, list[int]]] = field(default_factory=dict)  # name -> (ref node, markers)
    bone_of: dict[int, str] = field(default_factory=dict)  # node -> bone
    lead_steps: int = 0


def parse_deck(path) -> Deck:
    """The parts of a deck written by backends/calculix/deck.py that the traction read-back needs."""
    d = Deck()
    mode, name, contact, friction = None, None, None, {}
    interaction, nsets, pid_bone = None, {}, {}
    for raw in Path(path).read_text().splitlines():
        line = raw.strip()
        if line.startswith("**"):
            m = _BONE.match(line)
            if m:
                pid_bone[int(m.group(2))] = m.group(1)
                d.bones[m.group(1)] = (int(m.group(3)), list(range(int(m.group(6)), int(m.group(7)) + 1)))
            m = _CONTACT.match(line)
            if m:
                contact = m.group(1)
            if line.startswith("** settle"):
                d.lead_steps = 1
            continue
        if line.startswith("*"):
            key = line.upper()
            opts = dict((kv.split("=") + [""])[:2] for kv in (s.strip() for s in key.split(",")[1:]))
            name = None
            if key.startswith("*NODE") and not key.startswith("*NODE PRINT"):
                mode = "node"
            elif key.startswith("*ELEMENT"):
                mode = "wedge" if opts.get("TYPE") in ("C3D6", "C3D4") else None
                name = line.split("ELSET=")[1].split(",")[0].strip() if "ELSET=" in key else None
                if mode and name:
                    d.elsets.setdefault(name, [])
            elif key.startswith("*ELSET"):
                mode, name = "elset", line.split("=")[1].strip()
                d.elsets[name] = []
            elif key.startswith("*NSET"):
                mode, name = "nset", line.split("=")[1].strip()
                nsets[name] = []
            elif key.startswith("*SURFACE,"):
                mode, name = "surface", opts["NAME"]
            elif key.startswith("*SURFACE INTERACTION"):
                mode, interaction = None, opts["NAME"]
            elif key.startswith("*FRICTION"):
                mode = "friction"
            elif key.startswith("*CONTACT PAIR"):
                mode, name = "pair", opts["INTERACTION"]
            elif key.startswith("*RIGID BODY"):
                mode = None
                bone = pid_bone[int(opts["NSET"].replace("BONE", ""))]
                for n in nsets[opts["NSET"]]:
                    d.bone_of[n] = bone
            else:
                mode = None
            continue
        parts = [s.strip() for s in line.split(",") if s.strip()]
        if not parts or mode is None:
            continue
        if mode == "node":
            d.xyz[int(parts[0])] = np.array([fortran_float(x) for x in parts[1:4]])
        elif mode == "wedge":
            d.wedges[int(parts[0])] = tuple(int(x) for x in parts[1:])
            if name:
                d.elsets[name].append(int(parts[0]))
        elif mode in ("elset", "nset"):
            (d.elsets if mode == "elset" else nsets)[name].extend(int(x) for x in parts)
        elif mode == "surface":
            d.surfaces[name] = (parts[0], parts[1].upper())
        elif mode == "friction":
            friction[interaction] = float(parts[0])
            mode = None
        elif mode == "pair":
            d.pairs.append(Pair(contact, parts[0], parts[1], friction.get(name, 0.0)))
            mode = None
    return d


def faces(deck: Deck, surface: str) -> np.ndarray:
    """(m, 3) node ids of a surface's triangles, in the order that gives ccx's outward normal."""
    elset, face = deck.surfaces[surface]
    return np.array([[deck.wedges[e][c] for c in FACE_CORNERS[len(deck.wedges[e]), face]] for e in deck.elsets[elset]])


def rigid_maps(deck: Deck, inc) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per bone (A, b): current x = A X + b from the three pose markers' displacements."""
    out = {}
    for bone, (_ref, markers) in deck.bones.items():
        frames = []
        for moved in (False, True):
            x = [deck.xyz[m] + (inc.u.get(m, np.zeros(3)) if moved else 0.0) for m in markers]
            ex = (x[1] - x[0]) / np.linalg.norm(x[1] - x[0])
            ey = x[2] - x[0] - ex * (ex @ (x[2] - x[0]))
            ey /= np.linalg.norm(ey)
            frames.append((np.column_stack([ex, ey, np.cross(ex, ey)]), x[0]))
        (R0, o0), (R1, o1) = frames
        A = R1 @ R0.T
        out[bone] = (A, o1 - A @ o0)
    return out


def ccx_tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ccx's local tangential directions t1, t2 for unit normals n (m, 3) (springforc_n2f)."""
    near_x = 1.0 - np.abs(n[:, 0]) < 1.5231e-6
    t1 = np.where(near_x[:, None], np.array([0.0, 0.0, 1.0]) - n[:, 2:3] * n,
                  np.array([1.0, 0.0, 0.0]) - n[:, 0:1] * n)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(n, t1)


def _project(x, tri):
    """Distance from points x (k, 3) to triangles tri (k, 3, 3) and whether the projection is inside."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    h = np.einsum("ij,ij->i", x - a, nrm)
    q = x - h[:, None] * nrm
    inside = np.ones(len(x), bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v - u, q - u), nrm) >= -1e-9
    return h, inside, nrm


def slave_areas(deck: Deck, surface: str) -> dict[int, float]:
    """A third of each slave triangle's area to each of its nodes (ccx's springarea for triangles)."""
    out: dict[int, float] = defaultdict(float)
    for t in faces(deck, surface):
        a, b, c = (deck.xyz[k] for k in t)
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
        for k in t:
            out[int(k)] += area / 3.0
    return out


def assign(deck: Deck, rows: np.ndarray) -> list[int]:
    """The pair of each printed contact element: ccx prints them pair by pair, each pair's slave
    nodes in increasing order; a row goes to the current pair while its node belongs to that pair's
    slave surface and follows the last one, else to the next pair that has it (-1: none)."""
    members = [set(faces(deck, p.slave).ravel().tolist()) for p in deck.pairs]
    out, k, last = [], 0, -1
    for node in rows[:, 0].astype(int):
        j = k
        while j < len(members) and not (node in members[j] and (j > k or node > last)):
            j += 1
        if j == len(members):
            out.append(-1)
            continue
        k, last = j, node
        out.append(j)
    return out


def friction_by_contact(deck: Deck, inc, rows: np.ndarray, axis: np.ndarray, point: np.ndarray) -> dict:
    """Per (contact, bone): normal force N (sum p a), friction force sum |f|, friction moment about
    the axis through `point` (Nm, on that bone), and the nodes' use of the Coulomb cone."""
    maps = rigid_maps(deck, inc)
    pair_of = np.array(assign(deck, rows))
    out: dict = {}
    unassigned = int((pair_of < 0).sum())
    for j, pr in enumerate(deck.pairs):
        sel = pair_of == j
        if not sel.any():
            continue
        r = rows[sel]
        nodes = r[:, 0].astype(int)
        slave_bone = deck.bone_of[int(nodes[0])]
        tri_ids = faces(deck, pr.master)
        master_bone = deck.bone_of[int(tri_ids[0, 0])]
        A, b = maps[master_bone]
        tri = np.einsum("ij,nkj->nki", A, np.array([[deck.xyz[k] for k in t] for t in tri_ids])) + b
        As, bs = maps[slave_bone]
        xs = np.array([deck.xyz[k] for k in nodes]) @ As.T + bs
        cand = cKDTree(tri.mean(axis=1)).query(xs, k=min(12, len(tri)))[1].reshape(len(xs), -1)
        best_h = np.full(len(xs), np.inf)
        n = np.zeros((len(xs), 3))
        for c in range(cand.shape[1]):
            h, inside, nrm = _project(xs, tri[cand[:, c]])
            better = inside & (np.abs(h) < best_h)
            best_h[better] = np.abs(h[better])
            n[better] = nrm[better]
        lost = ~np.isfinite(best_h)  # no face projects: nearest centroid's normal
        if lost.any():
            n[lost] = _project(xs[lost], tri[cand[lost, 0]])[2]
        area = slave_areas(deck, pr.slave)
        a = np.array([area[int(k)] for k in nodes])
        t1, t2 = ccx_tangents(n)
        tau = r[:, 2:3] * t1 + r[:, 3:4] * t2
        f_fric = -tau * a[:, None]  # on the slave node
        f_norm = r[:, 1:2] * a[:, None] * n
        m = np.cross(xs - point, f_fric) @ axis / 1000.0
        loaded = r[:, 1] > 1e-6
        use = np.linalg.norm(tau, axis=1)[loaded] / np.maximum(pr.mu * r[loaded, 1], 1e-30) if pr.mu > 0 else []
        o = out.setdefault(pr.contact, {"N": 0.0, "fric": 0.0, "M": defaultdict(float), "use": [], "w": [],
                                        "Fn": np.zeros(3), "mu": 0.0, "muN": 0.0,
                                        "F": defaultdict(lambda: np.zeros(3))})
        o["N"] += float((r[:, 1] * a).sum())
        o["muN"] += pr.mu * float((r[:, 1] * a).sum())
        o["fric"] += float(np.linalg.norm(f_fric, axis=1).sum())
        o["M"][slave_bone] += float(m.sum())
        o["M"][master_bone] -= float(m.sum())  # the same force, reversed, at the same point
        o["use"].extend(np.asarray(use).tolist())
        if pr.mu > 0:  # the weights of the cone use: sides without friction have none
            o["w"].extend((r[loaded, 1] * a[loaded]).tolist())
        o["Fn"] += f_norm.sum(axis=0)
        o["F"][slave_bone] += f_fric.sum(axis=0)
        o["F"][master_bone] -= f_fric.sum(axis=0)
    out["_unassigned"] = unassigned
    return out


def report(out: dict) -> None:
    print("| contact | N = sum p a (N) | sum abs friction (N) | mu N (N) | friction moment about the axis (Nm, per bone) "
          "| resultant friction force (N, on the first bone) | cone use (force-weighted mean) "
          "| loaded nodes at the cone (> 0.99) |")
    print("|---|---|---|---|---|---|---|---|")
    for c, o in out.items():
        if c.startswith("_"):
            continue
        use, w = np.asarray(o["use"]), np.asarray(o["w"])
        mean = float((use * w).sum() / w.sum()) if len(use) else float("nan")
        at = f"{(use > 0.99).sum()}/{len(use)}" if len(use) else "-"
        ms = ", ".join(f"{b} {v:+.3f}" for b, v in o["M"].items())
        b, F = next(iter(o["F"].items()))
        print(f"| {c} | {o['N']:.1f} | {o['fric']:.2f} | {o['muN']:.2f} | {ms} | {b} ({F[0]:+.1f}, {F[1]:+.1f}, "
              f"{F[2]:+.1f}) | {mean:.3f} | {at} |")
    print(f"(contact elements not matched to a pair: {out['_unassigned']})")

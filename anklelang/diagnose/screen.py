"""Screen every candidate by its sensitivity signature, and pick the ones to refit.

For each candidate, finite-difference columns around a small value of its screened parameters; the
bounded least-squares projection of the residual onto [recalibration | candidate] says how much the
candidate explains *beyond* recalibration (the predicted BIC gain).  The refit set is the best of every
family the screen finds, close seconds on other bones, the best few overall and every DOF set of a named
boundary bone (refit.py fits them).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from anklelang.diagnose.mechanisms import Candidate
from anklelang.diagnose.observations import Observations
from anklelang.diagnose.recalibrate import Recalibration


@dataclass
class Screen:
    cand: Candidate
    chi2_lin: float  # mechanism alone, linearised
    chi2_lin_recal: float  # mechanism + recalibration, linearised
    explained: float  # fraction of the as-specified residual explained (alone)
    explained_beyond_recal: float  # fraction of the recalibrated residual explained
    score: float  # predicted BIC gain over recalibration
    x_lin: np.ndarray
    note: str = ""



def _lin(z: np.ndarray, J: np.ndarray, lb, ub) -> tuple[np.ndarray, float]:
    if J.shape[1] == 0:
        return np.zeros(0), float(z @ z)
    sol = lsq_linear(J, -z, bounds=(lb, ub))
    r = z + J @ sol.x
    return sol.x, float(r @ r)


def _screen_points(cand: Candidate) -> tuple[list[int], list[np.ndarray]]:
    """Parameter vectors whose runs give the candidate's signature (one per screened parameter)."""
    if cand.k == 0:
        return [], [np.zeros(0)]
    scan = getattr(cand, "scan_points", None)
    if scan is not None:  # a candidate read from the shared runs (a tare): screened at every pose of a scan
        return [], scan()
    off = cand.x_off()
    idx = [j for j, p in enumerate(cand.params) if p.screened]
    if not idx:  # parameters, none of them screened (they matter only once another is on): read as it stands
        return [], [off]
    pts = []
    for j in idx:
        p = cand.params[j]
        x = off.copy()
        x[j] = p.screen if p.screen != p.off else p.off + p.step
        pts.append(x)
    return idx, pts


def _screen_from(cand: Candidate, idx, pts, zs, z0: np.ndarray, rc: Recalibration) -> Screen:
    n = len(z0)
    chi0 = float(z0 @ z0)
    _, chi_r = _lin(z0, rc.J, rc.lower - rc.x0, rc.upper - rc.x0)
    if cand.k == 0 or not idx:  # no parameter, or a scan (_screen_points): the best point read
        best = min(range(len(zs)), key=lambda i: float(zs[i] @ zs[i]))
        z1 = zs[best]
        chi_m = float(z1 @ z1)
        _, chi_mr = _lin(z1, rc.J, rc.lower - rc.x0, rc.upper - rc.x0)
        x_lin, k_eff = pts[best], max(cand.k, 1)
    else:
        off = cand.x_off()
        lo, hi = cand.bounds()
        Jm = np.column_stack([(z - z0) / (x[j] - off[j]) for j, x, z in zip(idx, pts, zs)])
        d, chi_m = _lin(z0, Jm, lo[idx] - off[idx], hi[idx] - off[idx])
        J = np.hstack([rc.J, Jm])
        lb = np.r_[rc.lower - rc.x0, lo[idx] - off[idx]]
        ub = np.r_[rc.upper - rc.x0, hi[idx] - off[idx]]
        _, chi_mr = _lin(z0, J, lb, ub)
        x_lin = off.copy()
        x_lin[idx] += d
        k_eff = cand.k
    explained = 1.0 - chi_m / chi0 if chi0 > 0 else 0.0
    beyond = (chi_r - chi_mr) / chi_r if chi_r > 0 else 0.0
    score = (chi_r - chi_mr) - k_eff * math.log(max(n, 2))
    return Screen(cand, chi_m, chi_mr, explained, beyond, score, x_lin)


def screen_all(ev, cands: list[Candidate], obs: Observations, z0: np.ndarray, rc: Recalibration,
               progress=None) -> list[Screen]:
    plan = [(c, *_screen_points(c)) for c in cands]
    jobs = [(c, (x if c.k else None), obs, None) for c, _idx, pts in plan for x in pts]
    count = [0]

    def done():  # progress("screen", runs done, runs)
        count[0] += 1
        progress("screen", count[0], len(jobs))

    if progress:
        ev.on_done = done
    try:
        zs = ev.z_batch(jobs)
    finally:
        if progress:
            ev.on_done = None
    out, at = [], 0
    for c, idx, pts in plan:
        mine = zs[at:at + len(pts)]
        at += len(pts)
        if any(z is None for z in mine):
            out.append(Screen(c, np.inf, np.inf, 0.0, 0.0, -np.inf, np.zeros(c.k),
                              note="not evaluated: the candidate could not be simulated"))
        else:
            out.append(_screen_from(c, idx, pts, mine, z0, rc))
    return out


def screen(ev, cand: Candidate, obs: Observations, z0: np.ndarray, rc: Recalibration) -> Screen:
    return screen_all(ev, [cand], obs, z0, rc)[0]


SCREEN_FINDS = 0.02  # a family is "found" by the screen when it explains >= 2 % beyond recalibration
# another set of bones of a found family is refitted too when the screen finds it on its own (SCREEN_FINDS,
# a positive score), at most CLOSE_MAX per family by score: a loser costs its starts (rank.DOMINATED stops it
# there).  Session 9 dropped the rule "at least half as much as the family's best": with gravity on, a
# concealed 110 N pull on the fibula screened at 0.44 x the navicular force's share (0.19 against 0.44 of the
# recalibrated misfit; a force's response is not linear, the screen probes 20 N) and was never refitted.
CLOSE_MAX = 4


def refit_set(screens: list[Screen], n_top: int) -> list[Screen]:
    """The best candidate of every family the screen finds, the best of each other set of bones of
    that family the screen finds too (up to CLOSE_MAX), the n_top best overall, and every other
    zero-parameter choice of a chosen boundary bone (which DOFs: they cost one run set each).

    The other bones are refitted because a screen at the library's site and a small amplitude is not the
    refitted mechanism: a band 5 mm off the screened site screens below a band between other bones that
    mimics part of its effect (measured: talus-calcaneus third in its family, 0.45 against 0.75), and a
    110 N pull on the fibula below a force on the navicular (0.19 against 0.44)."""
    ok = [s for s in screens if np.isfinite(s.score)]
    out: dict[str, Screen] = {}
    for s in ok[:n_top]:
        out[s.cand.key] = s
    best_of: dict[str, Screen] = {}
    for s in ok:
        if s.cand.family not in best_of and (s.explained_beyond_recal >= SCREEN_FINDS or s.score > 0):
            best_of[s.cand.family] = s
            out.setdefault(s.cand.key, s)
    seen = {(s.cand.family, tuple(s.cand.bones)) for s in out.values()}
    added: dict[str, int] = {}
    for s in ok:
        top = best_of.get(s.cand.family)
        sig = (s.cand.family, tuple(s.cand.bones))
        if top is None or sig in seen or s.score <= 0 or added.get(s.cand.family, 0) >= CLOSE_MAX:
            continue
        if s.explained_beyond_recal >= SCREEN_FINDS:
            seen.add(sig)
            added[s.cand.family] = added.get(s.cand.family, 0) + 1
            out.setdefault(s.cand.key, s)
    groups = {s.cand.struct.get("group") for s in out.values() if s.cand.k == 0} - {None}
    for s in ok:
        if s.cand.k == 0 and s.cand.struct.get("group") in groups:
            out.setdefault(s.cand.key, s)
    return sorted(out.values(), key=lambda s: -s.score)


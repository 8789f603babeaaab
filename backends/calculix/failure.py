"""Where and why a ccx run stopped, in the model's terms, read from ccx's .sta and log.

ccx's own message ("increment size smaller than minimum") says neither where in the protocol
nor what would not settle.  This reads the increments back: the phase (and whether it was the
release of the seating springs) and how far into it the last converged increment got, how the
last increment was cut back, and which bone and DOF carried the largest residual force in the
failed attempts (ccx names a node; the rigid bodies' reference and rotation nodes are the
bones), with the contact element count of each attempt.
"""
from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass

_RESIDUAL = re.compile(r"largest residual force=\s*(\S+) in node (\d+) and dof (\d+)")
_CONTACTS = re.compile(r"Number of contact spring elements=(\d+)")
_CONVERGED = re.compile(r"(?m)^\s*convergence")
DOF = ("tx", "ty", "tz", "rx", "ry", "rz")


@dataclass
class Attempt:
    outcome: str  # "diverged" (ccx: divergence) or "not converging" (within ccx's iteration limit)
    residual: float  # N (N*mm on a rotation node) of the last iteration
    node: int
    dof: int  # 1..3
    contacts: int | None
    series: tuple[float, ...] = ()  # the largest residual of each iteration


def stalled(series, tail: int = 5, spread: float = 3.0) -> bool:
    """Whether the last `tail` residuals of an attempt neither fell nor grew beyond `spread` x:
    Newton cycling between states (a contact or friction state flipping between iterations),
    not a divergence that smaller increments would cure."""
    last = [abs(x) for x in series[-tail:]]
    return len(last) == tail and min(last) > 0 and max(last) / min(last) < spread


def failed_attempts(log_text: str) -> list[Attempt]:
    """The attempts of the last increment that ccx reattempted or gave up on, oldest first."""
    blocks = re.split(r"(?m)^\s*increment\s+\d+\s+attempt\s+\d+\s*$", log_text)
    out = []
    for block in blocks[1:]:
        res = _RESIDUAL.findall(block)
        if not res or _CONVERGED.search(block):
            continue  # converged (the next increment follows)
        contacts = _CONTACTS.findall(block)
        outcome = "diverged" if "divergence" in block else "not converging"
        value, node, dof = res[-1]
        out.append(Attempt(outcome, float(value), int(node), int(dof), int(contacts[-1]) if contacts else None,
                           tuple(float(v) for v, _, _ in res)))
    return out[-12:]


def node_name(info, node: int) -> str:
    """'<bone> <dof>' for a rigid body's reference/rotation node, else 'node N'."""
    for b in info.bones.values():
        if node == b.ref:
            return f"{b.name} (reference node {node})"
        if node == b.rot:
            return f"{b.name} (rotation node {node})"
    return f"node {node}"


def explain(info, log_text: str, incs) -> str:
    """One paragraph: where the run stopped (phase, share of it, input angle) and why."""
    done = incs[-1].time if incs else 0.0
    k = min(int(done + 1e-9), len(info.steps) - 1) if incs else 0
    if incs and abs(done - round(done)) < 1e-9 and k < len(info.steps) - 1 and done > 0:
        k = int(round(done))  # the last converged increment ended a step: the next one failed
    phase, angle, release = info.steps[k]
    frac = max(0.0, done - k)
    what = f"the release of the seating springs after phase {phase}" if release else f"phase {phase}"
    lead = info.lead_steps
    share = frac if release else info.phase_share(k, frac)  # of the phase, which may span two ccx steps
    where = f"ccx stopped in {what} (ccx step {k + 1 + lead} of {len(info.steps) + lead}) at {100 * share:.1f} % of it"
    if angle and not release:
        where += f" ({angle * share:.2f} of {angle:g} deg)"
    attempts = failed_attempts(log_text)
    if not attempts:
        return where + "; ccx's log names no failed attempt (see its .log)"
    most = Counter((a.node, a.dof) for a in attempts).most_common(1)[0][0]
    rot = any(most[0] == b.rot for b in info.bones.values())
    dof = DOF[most[1] - 1 + (3 if rot else 0)]
    n_div = sum(a.outcome == "diverged" for a in attempts)
    counts = sorted({a.contacts for a in attempts if a.contacts is not None})
    why = (f"; its last {len(attempts)} attempts failed ({n_div} diverging, {len(attempts) - n_div} not converging "
           f"within the iteration limit), the largest residual on {node_name(info, most[0])} {dof} in "
           f"{sum((a.node, a.dof) == most for a in attempts)} of them (last {attempts[-1].residual:.3g} "
           f"{'N*mm' if rot else 'N'})")
    if counts:
        why += f", {counts[0]}" + (f"-{counts[-1]}" if len(counts) > 1 else "") + " contact elements"
    cycling = [a for a in attempts if a.outcome == "not converging" and stalled(a.series)]
    if cycling:
        last = cycling[-1].series[-5:]
        why += (f"; in {len(cycling)} of the attempts the residual cycled between {min(last):.3g} and {max(last):.3g} "
                "without falling (a contact or friction state flipping between Newton iterations: smaller increments "
                "do not cure that)")
    return where + why

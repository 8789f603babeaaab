"""Read a ccx run (.dat node prints, .sta increments) back into the tables of the DART drivers.

Bone poses come from the three pose markers of each rigid body (frame origin and
10 mm along its X and Y axes), so they do not depend on how ccx parameterises its
rotation nodes; kinematics are then read out exactly as the static driver does
(anklelang.physics.kinematics.relative_motion).  Fiber forces are the deck's own
curve (the IR law) at the fiber lengths ccx's node positions give.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from anklelang.model import Model
from anklelang.physics.fiber import fiber_force
from anklelang.physics.kinematics import relative_motion
from anklelang.results import RunResult
from backends.calculix.deck import ROT_LENGTH, DeckInfo

_EXPONENT = re.compile(r"(\d)([+-]\d{3})$")
_HEADER = re.compile(r"^\s*(displacements|forces) \(.*\) for set (\S+) and time\s+(\S+)")


@dataclass
class Increment:
    time: float  # ccx total time: step k (0-based) runs from k to k + 1
    u: dict[int, np.ndarray] = field(default_factory=dict)  # node -> displacement (rot node: rotation)
    rf: dict[int, np.ndarray] = field(default_factory=dict)  # node -> reaction (rot node: moment)


def fortran_float(text: str) -> float:
    """A number as ccx prints it; below 1e-99 Fortran drops the E: '1.145601-151'."""
    try:
        return float(text)
    except ValueError:
        return float(_EXPONENT.sub(r"\1E\2", text))


def read_dat(path, lead: int = 0) -> list[Increment]:
    """Every converged increment's node prints, in file order; the `lead` ccx steps before the
    protocol (DeckInfo.lead_steps) are dropped and the times shifted so step 0 is its first phase."""
    incs: dict[float, Increment] = {}
    kind = None
    target: dict | None = None
    for line in Path(path).read_text(errors="replace").splitlines():
        m = _HEADER.match(line)
        if m:
            kind, t = m.group(1), float(m.group(3))
            inc = incs.setdefault(t, Increment(t))
            target = inc.u if kind == "displacements" else inc.rf
            continue
        parts = line.split()
        if target is not None and len(parts) == 4:
            try:
                target[int(parts[0])] = np.array([fortran_float(x) for x in parts[1:]])
            except ValueError:
                target = None
        elif parts:
            target = None
    out = [incs[t] for t in sorted(incs) if t > lead + 1e-9]
    for inc in out:
        inc.time -= lead
    return out


def read_contact_stress(path) -> dict[float, np.ndarray]:
    """ccx total time -> (k, 4) rows (slave node, pressure, tangential traction 1, 2) of every contact
    element, from the .dat of a deck written with contact_print (ccx's local t1/t2 on the master face;
    benchmarks/calculix_friction.py rebuilds them)."""
    out: dict[float, list] = {}
    rows = None
    for line in Path(path).read_text(errors="replace").splitlines():
        if line.lstrip().startswith("contact stress"):
            rows = out.setdefault(float(line.split()[-1]), [])
            continue
        parts = line.split()
        if rows is not None and len(parts) == 4:
            try:
                rows.append([fortran_float(x) for x in parts])
            except ValueError:
                rows = None
        elif parts:
            rows = None
    return {t: np.array(r).reshape(-1, 4) for t, r in out.items()}


def read_iterations(path, lead: int = 0) -> dict[float, int]:
    """Total time (shifted by `lead` steps, as read_dat) -> Newton iterations of that increment, from the .sta."""
    out = {}
    p = Path(path)
    if not p.exists():
        return out
    for line in p.read_text(errors="replace").splitlines():
        parts = line.split()
        if len(parts) >= 6 and parts[0].isdigit():
            try:
                out[round(float(parts[4]) - lead, 9)] = int(parts[3])
            except ValueError:
                continue
    return out


def pose(info: DeckInfo, bone: str, inc: Increment) -> tuple[np.ndarray, np.ndarray]:
    """(R, origin) of the bone's anatomical frame from its three markers."""
    m = info.bones[bone].markers
    x = [info.coordinates[k] + inc.u.get(k, np.zeros(3)) for k in m]
    ex = x[1] - x[0]
    ex /= np.linalg.norm(ex)
    ey = x[2] - x[0]
    ey -= ex * (ex @ ey)
    ey /= np.linalg.norm(ey)
    return np.column_stack([ex, ey, np.cross(ex, ey)]), x[0]


def to_run_result(model: Model, info: DeckInfo, incs: list[Increment], iterations: dict[float, int],
                  seconds: float) -> RunResult:
    proto = model.protocol(info.protocol)
    result = RunResult(protocol=info.protocol, driver="calculix", driver_seconds=seconds)
    R0 = {b.name: b.frame.R for b in model.bones}
    p0 = {b.name: np.asarray(b.frame.origin, float) for b in model.bones}
    phases = {ph.name: ph for ph in proto.phases}
    input_deg = 0.0
    moment_from = None
    for step, inc in enumerate(incs, start=1):
        k = min(int(np.ceil(inc.time - 1e-9)) - 1, len(info.steps) - 1)
        phase_name, angle_deg, release = info.steps[k]
        frac = 1.0 if release else inc.time - k
        bone, dof, sign = info.drive_dof[k]
        if bone:
            input_deg = round(angle_deg * info.phase_share(k, frac), 9)
            if dof >= 0:
                moment_from = (bone, dof, sign)
        for b in model.bones:
            if b.name == model.ground:
                continue
            R, x = pose(info, b.name, inc)
            yaw, pitch, roll, d = relative_motion(R, x, R0[b.name], p0[b.name])
            result.kinematics.append(dict(protocol=info.protocol, step=step, input_deg=input_deg, bone=b.name,
                                          yaw_deg=float(np.degrees(yaw)), pitch_deg=float(np.degrees(pitch)),
                                          roll_deg=float(np.degrees(roll)), dx_mm=float(d[0]), dy_mm=float(d[1]),
                                          dz_mm=float(d[2])))
        forces = _ligaments(info, inc)
        for owner, (f, e) in forces.items():
            result.ligaments.append(dict(protocol=info.protocol, step=step, input_deg=input_deg, ligament=owner,
                                         force_N=f, elongation_mm=e))
        loads_F = [l.force for l in phases[phase_name].loads]
        scale = sum(f for f, _ in forces.values()) + sum(abs(x) for x in loads_F) + 1.0
        moment = 0.0
        if moment_from is not None:  # about the current, else the last rotation (as the static driver)
            b_nodes = info.bones[moment_from[0]]
            moment = float(moment_from[2] * inc.rf.get(b_nodes.rot, np.zeros(3))[moment_from[1]] / 1000.0)
        result.loads.append(dict(protocol=info.protocol, step=step, input_deg=input_deg, phase=phase_name,
                                 moment_Nm=moment,
                                 residual=grounding_residual(info, inc, seat_share(info, k, inc.time)) / scale,
                                 iterations=iterations.get(round(inc.time, 9), 0)))
    return result


def _ligaments(info: DeckInfo, inc: Increment) -> dict[str, tuple[float, float]]:
    """Per ligament: (total fiber force N, mean elongation L - rest length mm)."""
    out: dict[str, list[float]] = {}
    for owner, a, b, rest, _init, toe, k in info.fibers:
        xa = info.coordinates[a] + inc.u.get(a, np.zeros(3))
        xb = info.coordinates[b] + inc.u.get(b, np.zeros(3))
        L = float(np.linalg.norm(xb - xa))
        acc = out.setdefault(owner, [0.0, 0.0, 0])
        acc[0] += float(fiber_force(L, rest, toe, k))
        acc[1] += L - rest
        acc[2] += 1
    return {o: (f, e / n) for o, (f, e, n) in out.items()}


def seat_share(info: DeckInfo, k: int, time: float) -> float:
    """The seating springs' share of their stiffness in step k at ccx time `time`: all of it
    through the protocol, ramped down (DeckInfo.seat_schedule) by their release: the temperature
    goes linearly from seat_temps[k][0] to [1] over step k."""
    if not info.seat_nodes:
        return 0.0
    t0, t1 = info.seat_temps[k] if k < len(info.seat_temps) else (0.0, 0.0)
    t = t0 + (t1 - t0) * min(max(time - k, 0.0), 1.0)
    return float(np.interp(t, *zip(*info.seat_schedule)))


def grounding_residual(info: DeckInfo, inc: Increment, seated: float = 0.0) -> float:
    """|force| (N) carried by the grounding springs (plus the seating springs at their share
    `seated`): translations plus moments / ROT_LENGTH."""
    total = 0.0
    for b in info.bones.values():
        for d in range(6):
            if not b.grounded[d]:
                continue
            node = b.ref if d < 3 else b.rot
            u = inc.u.get(node, np.zeros(3))[d % 3]
            k = (b.ground_k + seated * b.seat_k) if d < 3 else (b.ground_kr + seated * b.seat_kr) / ROT_LENGTH
            f = k * u
            total += f * f
    return float(np.sqrt(total))

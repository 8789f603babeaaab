"""Results of one protocol run, as tidy rows (the CSV files of `anklec run`).

Every driver returns a `RunResult`; studies and the diagnosis read responses
through `RunResult.value(...)` so they never depend on a driver's internals.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

KINEMATIC_QUANTITIES = ("yaw", "pitch", "roll", "dx", "dy", "dz")
KINEMATICS_COLUMNS = ("protocol", "step", "input_deg", "bone", "yaw_deg", "pitch_deg", "roll_deg",
                      "dx_mm", "dy_mm", "dz_mm")
LIGAMENT_COLUMNS = ("protocol", "step", "input_deg", "ligament", "force_N", "elongation_mm")
LOADS_COLUMNS = ("protocol", "step", "input_deg", "phase", "moment_Nm", "residual", "iterations")
CONTACT_COLUMNS = ("protocol", "step", "input_deg", "contact", "force_N", "min_gap_mm")


class SimulationError(RuntimeError):
    """A run that did not converge or could not start; says where and why.

    Where: protocol, phase, step (the load step, or the time step of the dynamic
    driver), `angle_deg` (the input angle of a rotate phase: target of the failed step,
    `last_deg` the last angle reached) and `time_s`.  Why: the message, the
    `residual` (vs `tolerance`), the `bodies` and the `dof` (e.g. "talus tz") carrying it; `hint`:
    what the user can try.
    """

    def __init__(self, message: str, *, protocol: str = "", phase: str = "", step: int = -1,
                 residual: float | None = None, bodies: tuple[str, ...] = (), angle_deg: float | None = None,
                 last_deg: float | None = None, time_s: float | None = None, dof: str = "", hint: str = "",
                 residual_name: str = "residual", tolerance: float | None = None):
        super().__init__(message)
        self.protocol, self.phase, self.step = protocol, phase, step
        self.residual, self.bodies = residual, bodies
        self.angle_deg, self.last_deg, self.time_s = angle_deg, last_deg, time_s
        self.dof, self.hint, self.residual_name, self.tolerance = dof, hint, residual_name, tolerance

    def __str__(self) -> str:  # one clear line for the CLI
        where = f"protocol {self.protocol!r}" + (f", phase {self.phase!r}" if self.phase else "")
        if self.step >= 0:
            where += f", step {self.step}"
        if self.angle_deg is not None:
            where += f" (at {self.angle_deg:.4g} deg"
            if self.last_deg is not None and abs(self.last_deg - self.angle_deg) > 1e-9:
                where += f", last converged {self.last_deg:.4g} deg"
            where += ")"
        if self.time_s is not None:
            where += f", t = {self.time_s:.4g} s"
        extra = ""
        if self.residual is not None:
            extra += f"; {self.residual_name} {self.residual:.3g}"
            if self.tolerance is not None:
                extra += f" (tolerance {self.tolerance:g})"
        if self.dof:
            extra += f"; largest at {self.dof}"
        if self.bodies:
            extra += f"; bodies: {', '.join(self.bodies)}"
        return f"{where}: {self.args[0]}{extra}"


@dataclass
class RunResult:
    protocol: str
    driver: str
    kinematics: list[dict] = field(default_factory=list)  # KINEMATICS_COLUMNS
    ligaments: list[dict] = field(default_factory=list)  # LIGAMENT_COLUMNS
    loads: list[dict] = field(default_factory=list)  # LOADS_COLUMNS
    contacts: list[dict] = field(default_factory=list)  # CONTACT_COLUMNS
    driver_seconds: float = 0.0
    converged: bool = True
    energy_ratio_max: float | None = None  # dynamic driver: max kinetic/internal energy ratio
    notes: list[str] = field(default_factory=list)  # warnings (e.g. unconstrained bone)

    # -- access ------------------------------------------------------------
    def last_step(self) -> int:
        return max(r["step"] for r in self.kinematics)

    def value(self, bone: str, quantity: str, input_deg: float | None = None) -> float:
        """A kinematic (yaw|pitch|roll deg, dx|dy|dz mm), `force` (ligament N) or `moment` (Nm).

        input_deg=None takes the last step; otherwise linear interpolation in input angle
        within the last phase that reaches it.
        """
        if quantity == "moment":
            rows, col, key = self.loads, "moment_Nm", None
        elif quantity in ("force", "elongation"):
            rows = [r for r in self.ligaments if r["ligament"] == bone]
            col, key = ("force_N" if quantity == "force" else "elongation_mm"), None
        else:
            rows = [r for r in self.kinematics if r["bone"] == bone]
            col = f"{quantity}_deg" if quantity in ("yaw", "pitch", "roll") else f"{quantity}_mm"
        if not rows:
            raise KeyError(f"no result rows for {bone!r} {quantity!r} in protocol {self.protocol!r}")
        if input_deg is None:
            return float(max(rows, key=lambda r: r["step"])[col])
        return _interp_last_phase(rows, col, input_deg)

    def series(self, bone: str, quantity: str) -> tuple[list[float], list[float]]:
        """(input_deg, value) over all steps, for figures."""
        if quantity == "moment":
            rows, col = self.loads, "moment_Nm"
        elif quantity in ("force", "elongation"):
            rows = [r for r in self.ligaments if r["ligament"] == bone]
            col = "force_N" if quantity == "force" else "elongation_mm"
        else:
            rows = [r for r in self.kinematics if r["bone"] == bone]
            col = f"{quantity}_deg" if quantity in ("yaw", "pitch", "roll") else f"{quantity}_mm"
        rows = sorted(rows, key=lambda r: r["step"])
        return [r["input_deg"] for r in rows], [r[col] for r in rows]

    # -- output --------------------------------------------------------------
    def write_csv(self, out_dir: Path, append: bool = False) -> None:
        out_dir.mkdir(parents=True, exist_ok=True)
        for name, cols, rows in (("kinematics.csv", KINEMATICS_COLUMNS, self.kinematics),
                                 ("ligaments.csv", LIGAMENT_COLUMNS, self.ligaments),
                                 ("loads.csv", LOADS_COLUMNS, self.loads),
                                 ("contacts.csv", CONTACT_COLUMNS, self.contacts)):
            write_rows(out_dir / name, cols, rows, append=append)


def last_rotation_steps(result: "RunResult") -> tuple[set[int], int | None]:
    """Steps of the last phase in which the input angle changes (and any after it),
    and the step just before it (the start of that rotation, angle 0).

    For a combined protocol (e.g. DF20 then ER30) this is the final rotation, so
    curves are drawn against that rotation's angle only.
    """
    rows = sorted(result.loads, key=lambda r: r["step"])
    if not rows:
        return {r["step"] for r in result.kinematics}, None
    phases: list[str] = []
    for r in rows:
        if not phases or phases[-1] != r["phase"]:
            phases.append(r["phase"])
    moving = [ph for ph in phases
              if len({round(r["input_deg"], 9) for r in rows if r["phase"] == ph}) > 1]
    if not moving:
        return {r["step"] for r in rows}, None
    last = moving[-1]
    steps = [r["step"] for r in rows if r["phase"] == last]
    first = min(steps)
    before = [r["step"] for r in rows if r["step"] < first]
    after = [r["step"] for r in rows if r["step"] > max(steps)]
    start = max(before) if before else None
    return set(steps) | set(after) | ({start} if start is not None else set()), start



def peak_moment(result: "RunResult") -> float:
    """Largest |moment| of the last rotation phase, with its sign: the peak moment of a loading case.

    Each phase records the moment about its own driven axis, so over a whole multi-phase case
    (EV11 then ER21) the largest value may be the pre-rotation's moment about another axis.  The
    thesis (3.3.3, Figure 33) and the cadaver rigs compare the moment of the final rotation (the
    external-rotation torque of EV+ER and DF+ER); a single-rotation case is its only phase.
    """
    keep, start = last_rotation_steps(result)
    vals = [r["moment_Nm"] for r in result.loads if r["step"] in keep and r["step"] != start]
    if not vals:
        raise KeyError(f"protocol {result.protocol!r} reported no moments")
    return float(max(vals, key=abs))


def write_rows(path: Path, cols, rows, append: bool = False) -> None:
    new = not (append and path.exists())
    with open(path, "a" if append else "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(cols), extrasaction="ignore")
        if new:
            w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def _interp_last_phase(rows, col, x):
    rows = sorted(rows, key=lambda r: r["step"])
    xs = [r["input_deg"] for r in rows]
    # search backwards for the segment containing x (the last time the input passes x)
    for i in range(len(rows) - 1, 0, -1):
        a, b = xs[i - 1], xs[i]
        if min(a, b) - 1e-9 <= x <= max(a, b) + 1e-9 and a != b:
            t = (x - a) / (b - a)
            return float(rows[i - 1][col] + t * (rows[i][col] - rows[i - 1][col]))
    if abs(xs[-1] - x) < 1e-6:
        return float(rows[-1][col])
    raise KeyError(f"input angle {x} deg is not reached (range {min(xs)}..{max(xs)})")

"""The static driver with the CalculiX deck's seating springs: how much of the ccx gap they explain.

    python benchmarks/static_seating_bias.py                      # refined ER30, both schedules
    python benchmarks/static_seating_bias.py --schedule after --friction 0

The CalculiX deck holds every free bone by seating springs (deck.SEAT_FRACTION of the bone's
summed fiber stiffness on each translation, times SEAT_ARM^2 on each rotation, towards its
neutral pose) and ramps them away by deck.SEAT_SCHEDULE: in a release step after the
protocol ("after", the session-6 deck) or inside the last rotation ("LO,HI": shares of its
angle, deck.SEAT_RELEASE_WINDOW).  Here the static driver gets the same springs as a proximal
term 1/2 d^T W d about the neutral pose (backends.dart.snap_through.Proximal, d = the bone
origin's translation and world rotation vector: ccx's reference node is the frame origin for
every bone that is not driven) with W scaled after every load step by the share the schedule
gives the next one; "after" appends a hold phase of 8 steps (the release step's 8 increments).
The driven bone's free translations get theirs only with --driven (ccx's sit at its rotation point,
here the proximal term is about its origin: the two coincide in the refined ER30; otherwise an
error).  Prints the
end values of the plain static run and of each seated one, and their differences (markdown).

The deck's other approximations, one at a time: --thickness-classes N replaces every cartilage
contact side's combined thicknesses by the means of N quantile classes (contact_cards.THICKNESS_BINS
= 8 in the deck; with --schedule none: no springs), --grounding keeps the deck's weak grounding
springs (GROUND_FRACTION, GROUND_ARM) on throughout.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dataclasses import replace  # noqa: E402

from anklelang.commands.run import end_values  # noqa: E402
from anklelang.compiler import compile_file  # noqa: E402
from anklelang.physics.forces import ForceModel  # noqa: E402
from backends.calculix import deck  # noqa: E402
from backends.dart.snap_through import Proximal  # noqa: E402
from backends.dart.static import run_static  # noqa: E402

RELEASE_STEPS = 8


class Seated(Proximal):
    """A ForceModel plus the seating springs at a share that can change between load steps."""

    def __init__(self, fm, W, centre, W_floor=None):
        super().__init__(fm, W, centre)
        self.W_full = W.copy()
        self.W_floor = np.zeros_like(W) if W_floor is None else W_floor  # the deck's weak grounding, always on

    def set_share(self, share: float) -> None:
        self.W = share * self.W_full + self.W_floor
        for i in range(len(self.bones)):
            self.H[6 * i:6 * i + 6, 6 * i:6 * i + 6] = self.W[i]

    def __getattr__(self, name):  # everything else (index, R0, p0, samples ...) is the wrapped model's
        return getattr(self.__dict__["fm"], name)


def seat_stiffness(model, fm, proto, fraction=deck.SEAT_FRACTION, arm=deck.SEAT_ARM, driven=False) -> np.ndarray:
    """(m, 6, 6) diagonal: the deck's seating springs (or, with its GROUND_FRACTION and GROUND_ARM, its
    grounding springs) on each free DOF of each bone."""
    fiber_k = {b: 0.0 for b in fm.bones}
    for _, fs in model.fiber_sets():
        fiber_k[fs.origin_bone] += fs.n * fs.stiffness
        fiber_k[fs.insertion_bone] += fs.n * fs.stiffness
    W = np.zeros((len(fm.bones), 6, 6))
    for i, name in enumerate(fm.bones):
        if name == model.ground or (name == proto.driven_bone and not driven):
            continue
        if name == proto.driven_bone:
            at = [ph.rotation.point for ph in proto.phases if ph.rotation is not None and ph.rotation.bone == name]
            origin = np.asarray(model.bone(name).frame.origin, float)
            if at and np.linalg.norm(np.asarray(at[0], float) - origin) > 1e-6:
                raise SystemExit(f"--driven: {name} turns about {at[0]}, not its origin: ccx's seating springs sit "
                                 "at the rotation point, which this proximal term cannot place")
        free = [any(ph.dofs.get(name, ("free",) * 6)[d] == "free" for ph in proto.phases) for d in range(6)]
        k = max(fraction * fiber_k[name], deck.GROUND_MIN)
        diag = [k if d < 3 else k * arm ** 2 for d in range(6)]
        W[i] = np.diag([v if f else 0.0 for v, f in zip(diag, free)])
    return W


def with_release_phase(model, name):
    """The protocol with a hold phase of RELEASE_STEPS after its last phase (the ccx release step)."""
    proto = model.protocol(name)
    last = proto.phases[-1]
    hold = last.model_copy(update={"name": "seat_release", "kind": "hold", "steps": RELEASE_STEPS,
                                   "rotation": None})
    proto = proto.model_copy(update={"phases": [*proto.phases, hold]})
    return model.model_copy(update={"protocols": [proto if p.name == name else p for p in model.protocols]})


def thickness_classes(fm, bins: int) -> None:
    """Each (contact, bone) side's combined thickness T -> the mean of its quantile class, as the deck
    takes it (contact_cards.write_classes; the deck classes its faces, here the samples)."""
    groups: dict = {}
    for i, sd in enumerate(fm.sides):
        if sd.law is not None:
            groups.setdefault((sd.contact, sd.bone_a), []).append(i)
    sides = list(fm.sides)
    for members in groups.values():
        T = np.concatenate([sides[i].thickness for i in members])
        edges = np.quantile(T, np.linspace(0.0, 1.0, bins + 1))
        which = np.clip(np.searchsorted(edges, T, side="right") - 1, 0, bins - 1)
        means = np.array([T[which == k].mean() if (which == k).any() else 0.0 for k in range(bins)])
        start = 0
        for i in members:
            n = len(sides[i].thickness)
            sides[i] = replace(sides[i], thickness=np.ascontiguousarray(means[which[start:start + n]]))
            start += n
    fm.sides = sides


def run_seated(model, protocol, schedule, friction, step_deg, bins: int = 0, grounding: bool = False,
               driven: bool = False):
    """End values of the static run with the seating springs released by `schedule` ("none": no
    springs), the thicknesses in `bins` classes if bins > 0, the deck's weak grounding springs kept on
    throughout if `grounding`."""
    if schedule == "after":
        model = with_release_phase(model, protocol)
    proto = model.protocol(protocol)
    fm = ForceModel(model)
    if bins:
        thickness_classes(fm, bins)
    if schedule == "none":
        opts = {"step_deg": step_deg} if step_deg else {}
        res = run_static(model, protocol, force_model=fm, friction=friction, **opts)
        return end_values(res), res
    floor = seat_stiffness(model, fm, proto, deck.GROUND_FRACTION, deck.GROUND_ARM, driven) if grounding else None
    seat = Seated(fm, seat_stiffness(model, fm, proto, driven=driven), fm.neutral(), floor)
    steps = []  # per load step: (phase index, fraction of the phase at its end)
    for k, ph in enumerate(proto.phases):
        n = ph.steps if ph.rotation is None or not step_deg else \
            max(1, int(np.ceil(abs(np.degrees(ph.rotation.angle)) / step_deg - 1e-9)))
        steps += [(k, (j + 1) / n) for j in range(n)]
    rotating = [k for k, ph in enumerate(proto.phases) if ph.rotation is not None]
    sched = np.array(deck.SEAT_SCHEDULE).T

    def share_at(k, frac):  # the seating share through step (k, frac)
        if schedule == "after":
            return 1.0 if proto.phases[k].name != "seat_release" else float(np.interp(frac, *sched))
        lo, hi = schedule
        if k < rotating[-1]:
            return 1.0
        if k > rotating[-1]:
            return 0.0
        return float(np.interp((frac - lo) / (hi - lo), *sched)) if frac > lo else 1.0

    def progress(done, total):  # after step `done`: the share of the next one (its end, as ccx's curves)
        if done < len(steps):
            seat.set_share(share_at(*steps[done]))

    seat.set_share(share_at(*steps[0]))
    opts = {"step_deg": step_deg} if step_deg else {}
    res = run_static(model, protocol, force_model=seat, friction=friction, progress=progress, **opts)
    return end_values(res), res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "refined.ankle"))
    ap.add_argument("--protocol", default="ER30")
    ap.add_argument("--friction", type=float, default=None, help="every contact's friction (default: the spec's)")
    ap.add_argument("--step-deg", type=float, default=None)
    ap.add_argument("--schedule", action="append", default=None,
                    help='"after", "none" or LO,HI (repeatable; default: after and 0.25,0.75)')
    ap.add_argument("--thickness-classes", type=int, default=0, help="combined thicknesses in N classes")
    ap.add_argument("--grounding", action="store_true", help="keep the deck's weak grounding springs on too")
    ap.add_argument("--driven", action="store_true", help="the driven bone's free translations get the springs too")
    args = ap.parse_args(argv)
    schedules = args.schedule or ["after", "0.25,0.75"]
    model = compile_file(args.spec)
    t0 = time.process_time()
    plain = end_values(run_static(model, args.protocol, friction=args.friction,
                                  **({"step_deg": args.step_deg} if args.step_deg else {})))
    runs = {}
    for s in schedules:
        sched = s if s in ("after", "none") else tuple(float(x) for x in s.split(","))
        runs[s] = run_seated(model, args.protocol, sched, args.friction, args.step_deg, args.thickness_classes,
                             args.grounding, args.driven)[0]
    print(f"friction {args.friction if args.friction is not None else 'spec'}, thickness classes "
          f"{args.thickness_classes or 'none'}, grounding {'on' if args.grounding else 'off'}, driven bone's springs "
          f"{'on' if args.driven else 'off'}, "
          f"{time.process_time() - t0:.0f} s CPU")
    head = " | ".join(f"seated {s} | diff" for s in schedules)
    print(f"| bone | quantity | static | {head} |\n|---|---|---|" + "---|---|" * len(schedules))
    for bone, kin in plain["kinematics"].items():
        for q, v in kin.items():
            cells = " | ".join(f"{runs[s]['kinematics'][bone][q]:.3f} | {runs[s]['kinematics'][bone][q] - v:+.3f}"
                               for s in schedules)
            print(f"| {bone} | {q} | {v:.3f} | {cells} |")
    print(f"\n| ligament | static (N) | {head} |\n|---|---|" + "---|---|" * len(schedules))
    for lig, d in plain["ligaments"].items():
        f = d["force_N"]
        cells = " | ".join(f"{runs[s]['ligaments'][lig]['force_N']:.2f} | "
                           + (f"{100 * (runs[s]['ligaments'][lig]['force_N'] - f) / f:+.1f} %" if f >= 5 else
                              f"{runs[s]['ligaments'][lig]['force_N'] - f:+.2f} N") for s in schedules)
        print(f"| {lig} | {f:.2f} | {cells} |")
    cells = " | ".join(f"{runs[s]['moment_Nm']:.3f} | {runs[s]['moment_Nm'] - plain['moment_Nm']:+.3f}"
                       for s in schedules)
    print(f"| moment (Nm) | {plain['moment_Nm']:.3f} | {cells} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

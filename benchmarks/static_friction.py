"""What friction carries in the static driver, per contact: the Coulomb forces of its samples.

    python benchmarks/static_friction.py                       # refined ER30, 1 deg steps, the end
    python benchmarks/static_friction.py --at 10 --no-gravity  # at 10 deg of the turn, without the bones' weight

Per contact and bone at the chosen step: the normal force N = sum of the samples' a p, the sum of
the friction force magnitudes, the friction moment about the protocol's rotation axis (Nm, on that
bone; the other bone of the contact gets the opposite), and how many engaged samples slide (at the
cone, f1 = 1).  The friction force of sample j is mu N_j f1(|s|) against its slip s, as
anklelang.physics.friction computes it (its lagged normal force and normal).  Same table as
benchmarks/calculix_friction.py gives for a ccx run.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def friction_by_contact(fr, fm, R, p, axis, point) -> dict:
    """Per contact: N, sum |f|, mu N, moment about the axis per bone (Nm), sliding / engaged samples."""
    e, x, s, f1, mag = fr.engaged_slips(R, p)
    ib = fr.ib[e]
    xs = np.linalg.norm(s, axis=1)
    F_a = -np.einsum("nij,nj->ni", R[ib], s / np.maximum(xs, 1e-15)[:, None]) * mag[:, None]  # on bone A
    m_a = np.cross(x - point, F_a) @ axis / 1000.0
    side = fr.point_side[e]
    out: dict = {}
    for i, sd in enumerate(fm.sides):
        sel = side == i
        if not sel.any():
            continue
        o = out.setdefault(sd.contact, {"N": 0.0, "fric": 0.0, "M": defaultdict(float), "slide": 0, "n": 0,
                                        "mu": float(fr.side_mu[i]),
                                        "F": defaultdict(lambda: np.zeros(3))})
        o["N"] += float(fr.muN[e][sel].sum() / max(fr.side_mu[i], 1e-300))
        o["fric"] += float(mag[sel].sum())
        o["M"][fm.bones[sd.bone_a]] += float(m_a[sel].sum())
        o["M"][fm.bones[sd.bone_b]] -= float(m_a[sel].sum())
        o["F"][fm.bones[sd.bone_a]] += F_a[sel].sum(axis=0)
        o["F"][fm.bones[sd.bone_b]] -= F_a[sel].sum(axis=0)
        o["slide"] += int((f1[sel] > 0.999).sum())
        o["n"] += int(sel.sum())
    return out


def report(out: dict, moment: float) -> None:
    print("| contact | N = sum a p (N) | sum abs friction (N) | mu N (N) | friction moment about the axis (Nm, per bone) "
          "| resultant friction force (N, on the first bone) | engaged samples sliding |")
    print("|---|---|---|---|---|---|---|")
    for c, o in out.items():
        ms = ", ".join(f"{b} {v:+.3f}" for b, v in o["M"].items())
        b, F = next(iter(o["F"].items()))
        print(f"| {c} | {o['N']:.1f} | {o['fric']:.2f} | {o['mu'] * o['N']:.2f} | {ms} | {b} ({F[0]:+.1f}, {F[1]:+.1f}, "
              f"{F[2]:+.1f}) | {o['slide']}/{o['n']} |")
    print(f"reaction moment {moment:.3f} Nm")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "refined.ankle"))
    ap.add_argument("--protocol", default="ER30")
    ap.add_argument("--step-deg", type=float, default=1.0)
    ap.add_argument("--at", type=float, help="input angle (deg) of the step to read (default: the last step)")
    ap.add_argument("--no-gravity", action="store_true", help="without the bones' weight (the CalculiX deck has none)")
    ap.add_argument("--friction", type=float, help="every contact's coefficient (default: the spec's)")
    a = ap.parse_args(argv)
    import backends.dart.static as st
    from anklelang.compiler import compile_file
    from anklelang.physics import friction as frmod

    model = compile_file(a.spec)
    if a.no_gravity:
        model = model.model_copy(update={"gravity": None})
    got, keep = {}, {}

    class Recording(frmod.Friction):  # the run's friction state, to read at the chosen step
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            got["fr"] = self

    def record(result, fm, dm, R, p, step, input_deg, phase, res, iters, driven, drive, ev):
        st_record(result, fm, dm, R, p, step, input_deg, phase, res, iters, driven, drive, ev)
        if drive is not None and (a.at is None or abs(input_deg - a.at) < 1e-6 or not keep):
            axis, point = drive.axis_point(R, p)
            keep.update(step=step, deg=input_deg, moment=result.loads[-1]["moment_Nm"],
                        out=friction_by_contact(got["fr"], fm, R, p, np.asarray(axis, float), np.asarray(point)))

    st_record, st.Friction, st._record = st._record, Recording, record
    t0 = time.process_time()
    st.run_static(model, a.protocol, step_deg=a.step_deg, friction=a.friction)
    print(f"static {a.protocol} ({'no gravity' if a.no_gravity else 'gravity as in the spec'}), step {keep['step']} "
          f"at {keep['deg']:g} deg; {time.process_time() - t0:.1f} s CPU")
    report(keep["out"], keep["moment"])


if __name__ == "__main__":
    main()

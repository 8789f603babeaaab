"""Is a tare between two load steps read right?  The preload's poses at the spec's 5 steps, interpolated,
against a run whose 25 steps land on each pose (readout.part_way_steps reads a part-way tare linearly
between the run's steps; issue 13 item 4 asks that this be proved, not assumed).

    nice -n 10 .venv/bin/python benchmarks/tare_interpolation.py [FINE_STEPS]

Prints, per preload fraction k/FINE, the largest |interpolated - landed| over the four Table 12 cases and
every kinematic channel of every bone, in recording SDs (0.5 deg, 0.2 mm); the same without a tare (what the
finer steps change by themselves); and, for the concealed cases zeroed_seated and zeroed_partway
(tests/concealed_cases.py), the recorded channels of their truths against the 5-step spec read at the
truth's tare.  ~10 s CPU.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

SD = {"deg": 0.5, "mm": 0.2}


def _sd(q: str) -> float:
    return SD["deg"] if q in ("yaw", "pitch", "roll") else SD["mm"]


def main() -> int:
    import concealed_cases as T

    from anklelang.compiler import compile_text
    from anklelang.diagnose import readout
    from anklelang.diagnose.mechanisms.base import map_phases
    from anklelang.physics.forces import ForceModel
    from backends.dart import simulate
    from backends.dart.prefix import PrefixStore

    fine_n = int(sys.argv[1]) if len(sys.argv) > 1 else 25
    base = compile_text(T._truth_text("none"), T.REFINED)
    fine = map_phases(base, lambda ph: ph.model_copy(update={"steps": fine_n}) if ph.name == "preload" else ph)
    er30 = next(p for p in base.protocols if p.name == "ER30")
    coarse_n = next(ph.steps for ph in er30.phases if ph.name == "preload")
    load = readout.ramped_load(er30, "preload")

    def runs(model):
        fm, store = ForceModel(model), PrefixStore()
        return {c: simulate(model, p, driver="static", force_model=fm, prefix_store=store)
                for c, (p, _a) in T.CASES.items()}

    t0 = time.process_time()
    coarse, landed = runs(base), runs(fine)

    def recorded(R, zero):
        return np.array([readout.as_recorded(R[c], b, q, a, None, zero) / _sd(q) for c, (_p, angles) in T.CASES.items()
                         for a in angles for b, q in T.CHANNELS])

    d0 = recorded(landed, None) - recorded(coarse, None)
    print(f"the preload in {fine_n} steps against {coarse_n}, no tare, recorded channels: RMS {np.sqrt(np.mean(d0**2)):.3f}, "
          f"max {np.abs(d0).max():.3f} SDs")
    bones = [b.name for b in base.bones if b.name != base.ground]
    print(f"tare at k/{fine_n} of the preload: max |{coarse_n}-step interpolation - {fine_n}-step pose| (SDs, every bone "
          "and channel, four cases):")
    cells = []
    for k in range(1, fine_n + 1):
        f = k / fine_n
        if f < 1 / coarse_n - 1e-12:
            continue  # before the spec's first load step: not read there (the candidate's lower bound)
        worst = 0.0
        for c in T.CASES:
            (s_f, _w), = readout.zero_steps(landed[c], readout.part_way(fine, "preload", load=f * load))
            at = readout.zero_steps(coarse[c], readout.part_way(base, "preload", load=f * load))
            for b in bones:
                for q in readout.KIN:
                    v = sum(w * readout.value_at_step(coarse[c], b, q, s) for s, w in at)
                    worst = max(worst, abs(readout.value_at_step(landed[c], b, q, s_f) - v) / _sd(q))
        cells.append(f"{f:.2f}: {worst:.2f}")
    print("  " + ", ".join(cells))
    for kind in ("zeroed_seated", "zeroed_partway"):
        truth_runs = landed if kind in T.PRELOAD_STEPS else coarse
        n = T.PRELOAD_STEPS.get(kind, coarse_n)
        k = T.ZERO_AT[kind][1]
        d = recorded(truth_runs, T.ZERO_AT[kind]) - recorded(coarse, readout.part_way(base, "preload", load=k / n * load))
        sig = recorded(truth_runs, T.ZERO_AT[kind]) - recorded(truth_runs, None)
        print(f"{kind}: truth (tare at step {k} of {n}, {k / n * load:.2f} N) - spec read there: RMS "
              f"{np.sqrt(np.mean(d**2)):.3f}, max {np.abs(d).max():.3f} SDs (the tare's own signal: RMS "
              f"{np.sqrt(np.mean(sig**2)):.2f} SDs)")
    print(f"{time.process_time() - t0:.0f} s CPU, load {os.getloadavg()[1]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

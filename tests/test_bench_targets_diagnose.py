"""benchmarks/bench_targets.py's diagnose row times `anklec diagnose` with the harness's options.

The row runs benchmarks/concealed_effects.py (recordings and diagnosis at tests/concealed_cases.py's set-up)
and then `anklec diagnose` alone on those recordings, and says the two diagnosis.json agree.  Its command
had the set-up written out (10 deg, 3 mm): when the proof tier's step changed, the row would diagnose at
another step than the harness (and fail, or time another diagnosis than the one it names).
"""
from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_diagnose_row_takes_the_harness_set_up(monkeypatch, tmp_path):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    threads = {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    import bench_targets  # (its _timing sets BLAS threads in the environment: the suite's is restored)
    import concealed_cases as T

    for v, was in threads.items():
        if was is None:
            os.environ.pop(v, None)
        else:
            os.environ[v] = was

    monkeypatch.setattr(T, "STEP_DEG", 2.5)
    monkeypatch.setattr(T, "CONTACT_RES", 2.0)
    monkeypatch.setattr(T, "HOLDOUT", ["DF20_EV20_ER30", "ER30"])
    cmd = bench_targets.diagnose_command(tmp_path / "recordings.csv", tmp_path / "cli")
    opt = {cmd[i]: cmd[i + 1] for i in range(len(cmd) - 1) if cmd[i].startswith("--")}
    assert opt["--step-deg"] == "2.5" and opt["--contact-resolution"] == "2"
    assert opt["--holdout"] == "DF20_EV20_ER30,ER30" and opt["--sites"] == "1"
    assert cmd[1:3] == ["diagnose", T.REFINED] and opt["--data"] == str(tmp_path / "recordings.csv")

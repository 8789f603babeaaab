"""Resume after SIGKILL or a clean stop (SIGTERM): no sample lost or redone, final tables identical
to an uninterrupted run."""
from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from anklelang.model import DesignVariable, Study
from anklelang.studies.evaluator import EvaluatorRef
from anklelang.studies.sensitivity import run_sensitivity
from anklelang.studies.store import ResultStore
from conftest import kill_leftovers, tiny_study_block

N = 48
COEF = {"talus.yaw": {"ligament.L0.toe": -3.0, "ligament.L1.toe": 1.2},
        "navicular.roll": {"ligament.L2.toe": 0.8, "ligament.L0.fibers": 0.05}}

RUNNER = """
import json, sys
from anklelang.model import Study
from anklelang.studies.evaluator import EvaluatorRef
from anklelang.studies.sensitivity import run_sensitivity
if __name__ == "__main__":
    study = Study.model_validate_json(sys.argv[1])
    ref = EvaluatorRef(**json.loads(sys.argv[2]))
    run_sensitivity(study, ref, sys.argv[3], workers=2, resume=len(sys.argv) > 4, figures=False)
"""


def _study() -> Study:
    vs = [DesignVariable(path=f"ligament.L{i}.toe", lower=0, upper=5, default=0) for i in range(4)]
    vs.append(DesignVariable(path="ligament.L0.fibers", lower=3, upper=12, default=5, integer=True))
    return Study(name="sens", kind="sensitivity", variables=vs, protocols=["ER30"],
                 responses=list(COEF), options={"samples": N, "seed": 9})


def _ref(sleep: float) -> EvaluatorRef:
    return EvaluatorRef("anklelang.studies.synthetic:linear_response",
                        {"coefficients": COEF, "noise_sd": 0.2, "sleep": sleep})


def _sample_lines(d: Path) -> list[dict]:
    lines = (d / "samples.jsonl").read_text().splitlines()[1:]
    return [json.loads(l) for l in lines if l.endswith("}")]


@pytest.mark.slow
def test_resume_after_sigkill_matches_uninterrupted_run(tmp_path):
    study, ref = _study(), _ref(sleep=0.08)
    killed = tmp_path / "killed"
    script = tmp_path / "runner.py"
    script.write_text(RUNNER)
    args = [sys.executable, str(script), study.model_dump_json(),
            json.dumps({"target": ref.target, "kwargs": ref.kwargs}), str(killed)]
    proc = subprocess.Popen(args, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    try:
        while time.time() < deadline:
            if (killed / "samples.jsonl").exists() and len(_sample_lines(killed)) >= 12:
                break
            if proc.poll() is not None:
                pytest.fail(f"study ended before the kill: {proc.stderr.read().decode()}")
            time.sleep(0.02)
        else:
            pytest.fail("the study did not record 12 samples within 60 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the study and its workers, mid-run
        proc.wait()
    before = {d["index"] for d in _sample_lines(killed)}
    assert 12 <= len(before) < N, "the kill must land mid-run"
    # a report of what is finished runs nothing and changes nothing in the store
    store_text = (killed / "samples.jsonl").read_text()
    partial = run_sensitivity(study, ref, killed, report_only=True, figures=False)
    assert partial.ran_now == 0 and partial.ok == len(before)
    assert len((killed / "samples.csv").read_text().splitlines()) == len(before) + 1
    assert (killed / "samples.jsonl").read_text() == store_text
    # resume (with the same definition, in-process) runs only the rest
    res = run_sensitivity(study, ref, killed, workers=0, resume=True, figures=False)
    assert res.ran_now == N - len(before)
    lines = _sample_lines(killed)
    assert sorted(d["index"] for d in lines) == list(range(N))  # none lost, none redone
    with pytest.raises(Exception, match="different study"):  # another seed must not mix in
        ResultStore(killed, "another-hash", resume=True)
    # an uninterrupted run with the same seed writes the same tables
    clean = tmp_path / "clean"
    run_sensitivity(study, _ref(sleep=0.0), clean, workers=0, figures=False)
    for name in ("samples.csv", "sensitivity.csv", "mr2.csv", "tables.md"):
        assert (killed / name).read_text() == (clean / name).read_text(), name
    # resuming a finished run does nothing and changes nothing
    again = run_sensitivity(study, ref, killed, workers=0, resume=True, figures=False)
    assert again.ran_now == 0
    assert (killed / "samples.csv").read_text() == (clean / "samples.csv").read_text()


def test_optimization_resume_reuses_every_stored_evaluation(tmp_path, monkeypatch):
    import numpy as np

    from anklelang.studies import optimize
    from anklelang.studies.doe import Variable
    from anklelang.studies.objective import kinematic_targets
    from anklelang.studies.store import EvaluationCache, StoreMismatch

    names = [f"ligament.L{i}.toe" for i in range(3)]
    variables = [Variable(n, 0.0, 3.0) for n in names]
    cases = {"ER": "ER", "IR": "IR"}

    def ref_for(responses):
        return EvaluatorRef("anklelang.studies.synthetic:toe_twin",
                            {"variables": names, "cases": list(cases), "responses": responses, "seed": 2})

    truth = dict(zip(names, (0.5, 1.0, 1.5)))
    recs = optimize.twin_data(None, truth, cases, seed=1, ref_for=ref_for)
    problem = optimize.FitProblem(variables, kinematic_targets(recs, cases), ref_for)
    first = optimize.run_optimization(problem, tmp_path, method="both", workers=0, seed=4, max_outer=2)
    n_cached = len((tmp_path / "evaluations.jsonl").read_text().splitlines()) - 1
    assert n_cached > 50
    with pytest.raises(StoreMismatch, match="--resume"):
        optimize.run_optimization(problem, tmp_path, method="both", workers=0, seed=4, max_outer=2)
    # a resumed run must not evaluate anything: make any real evaluation fail loudly
    calls = []
    real_run = optimize.Runner.run
    monkeypatch.setattr(optimize.Runner, "run", lambda self, tasks, cb: (calls.extend(tasks), real_run(self, tasks, cb)))
    toe_before = (tmp_path / "toe.csv").read_text()
    again = optimize.run_optimization(problem, tmp_path, method="both", workers=0, seed=4, max_outer=2, resume=True)
    assert calls == []
    assert (tmp_path / "toe.csv").read_text() == toe_before
    for m in ("ga", "lm"):
        assert np.array_equal(first[m].x, again[m].x)
    assert len((tmp_path / "evaluations.jsonl").read_text().splitlines()) - 1 == n_cached


# -- SIGTERM / SIGINT: a clean stop of `anklec study` --------------------------------------------
SLOW_EVALUATOR = """
from anklelang.studies.synthetic import study_linear


def slow_linear(responses, variables):
    return study_linear(responses, variables, sleep=0.1)
"""
STUDY_BLOCK = tiny_study_block(samples=60)


def _processes() -> dict[int, tuple[int, int]]:
    """pid -> (parent pid, process group) of every live, non-zombie process (psutil, else /proc)."""
    out = {}
    try:
        import psutil
    except ImportError:
        for d in Path("/proc").iterdir():
            try:
                state, ppid, pgid = (d / "stat").read_text().rsplit(")", 1)[1].split()[:3]
            except (OSError, ValueError):  # not a process, or gone meanwhile
                continue
            if state != "Z":
                out[int(d.name)] = (int(ppid), int(pgid))
        return out
    for p in psutil.process_iter(["ppid", "status"]):
        try:
            if p.info["status"] != psutil.STATUS_ZOMBIE:
                out[p.pid] = (p.info["ppid"], os.getpgid(p.pid))
        except (psutil.Error, ProcessLookupError):
            continue
    return out


def _descendants(pid: int) -> set[int]:
    procs, found, todo = _processes(), set(), [pid]
    while todo:
        parent = todo.pop()
        kids = {c for c, (ppid, _) in procs.items() if ppid == parent} - found
        found |= kids
        todo.extend(kids)
    return found


def _slow_study(tmp_path: Path, tiny_spec_files, out: Path) -> tuple[dict, list[str], Path]:
    """(environment, `anklec study` arguments, spec) of a 60-sample study on 2 workers, 0.1 s a sample."""
    (tmp_path / "slow_eval.py").write_text(SLOW_EVALUATOR)
    (tmp_path / "spec").mkdir()
    spec = tiny_spec_files(tmp_path / "spec", extra=STUDY_BLOCK)
    env = dict(os.environ, ANKLELANG_CACHE=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join([str(tmp_path), *filter(None, [os.environ.get("PYTHONPATH")])]))
    argv = ["study", str(spec), "sens", "-o", str(out), "--workers", "2", "--quiet", "--no-figures",
            "--evaluator", "slow_eval:slow_linear"]
    return env, argv, spec


@pytest.mark.slow
@pytest.mark.parametrize("signame, code", [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_stop_signal_ends_the_workers_keeps_the_store_and_prints_the_resume_command(
        signame, code, tmp_path, tiny_spec_files, monkeypatch):
    from anklelang.cli import build_parser, main

    out = tmp_path / "stopped"
    env, argv, spec = _slow_study(tmp_path, tiny_spec_files, out)
    cli = [sys.executable, "-m", "anklelang.cli"]
    # SIGINT starts ignored, as for a background job of a non-interactive shell (`anklec study ... &`)
    ignore_int = ["sh", "-c", 'trap "" INT; exec "$0" "$@"'] if signame == "SIGINT" else []
    log = tmp_path / "stderr.txt"  # a file, not a pipe: a surviving worker must not hold up the wait
    with open(log, "w") as fh:
        proc = subprocess.Popen(ignore_int + cli + argv, env=env, start_new_session=True,
                                stdout=subprocess.DEVNULL, stderr=fh)
    try:
        deadline = time.time() + 45
        while time.time() < deadline:
            if (out / "samples.jsonl").exists() and len(_sample_lines(out)) >= 12:
                break
            if proc.poll() is not None:
                pytest.fail(f"study ended before the signal: {log.read_text()}")
            time.sleep(0.02)
        else:
            pytest.fail("the study did not record 12 samples within 45 s")
        workers = _descendants(proc.pid)
        assert len(workers) >= 2, "the study should run a pool of 2 worker processes"
        t0 = time.time()
        proc.send_signal(getattr(signal, signame))  # to the study process only, as `kill PID` does
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the study did not exit within 15 s of {signame}")
        stopped_in = time.time() - t0
        err = log.read_text()
        assert proc.returncode == code and stopped_in < 5.0, (proc.returncode, stopped_in, err)
        # no worker survives its study: neither a child seen before the signal nor any process of its group
        deadline = time.time() + 5
        while True:
            survivors = [p for p, (_, pgid) in _processes().items() if p in workers or pgid == proc.pid]
            if not survivors or time.time() > deadline:
                break
            time.sleep(0.1)
        assert survivors == [], "worker processes outlived the stopped study"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever is left of it, also when the test failed
        except ProcessLookupError:
            pass
        proc.wait()
    # one clear line, no traceback: how many samples are stored and the exact command that resumes
    assert "Traceback" not in err
    line, = [x for x in err.splitlines() if signame in x]
    assert line.startswith(f"anklec: study 'sens' stopped by {signame}: ")
    stored = _sample_lines(out)
    assert f": {len(stored)} of 60 samples stored in {out / 'samples.jsonl'};" in line
    assert 12 <= len(stored) < 60, "the signal must land mid-run"
    # the store is intact: every line whole, no sample twice, no sample wrongly marked failed
    store_text = (out / "samples.jsonl").read_text()
    assert store_text.endswith("\n") and len(store_text.splitlines()) == len(stored) + 1
    assert len({d["index"] for d in stored}) == len(stored) and all(d["status"] == "ok" for d in stored)
    resume = shlex.split(line.split("resume with: ", 1)[1])
    assert resume[:2] == ["anklec", "study"] and resume[-1] == "--resume"
    parse = build_parser().parse_args
    assert vars(parse(resume[1:])) == dict(vars(parse(argv)), resume=True)  # the same options, + --resume
    # the printed command completes the run, adding only the missing samples
    done = subprocess.run(cli + resume[1:], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert (out / "samples.jsonl").read_text().startswith(store_text)
    assert sorted(d["index"] for d in _sample_lines(out)) == list(range(60))  # none lost, none redone
    assert f"({60 - len(stored)} run now)" in done.stderr
    # ... and writes the same tables as an uninterrupted run
    monkeypatch.setenv("ANKLELANG_CACHE", str(tmp_path / "cache"))
    clean = tmp_path / "clean"
    assert main(["study", str(spec), "sens", "-o", str(clean), "--workers", "0", "--quiet", "--no-figures",
                 "--evaluator", "anklelang.studies.synthetic:study_linear"]) == 0
    for name in ("samples.csv", "sensitivity.csv", "mr2.csv", "tables.md"):
        assert (out / name).read_text() == (clean / name).read_text(), name


# -- SIGKILL of the study process: its workers must not outlive it -----------------------------------
@pytest.mark.slow
def test_workers_exit_when_the_study_process_is_killed(tmp_path, tiny_spec_files):
    out = tmp_path / "killed"
    env, argv, _spec = _slow_study(tmp_path, tiny_spec_files, out)
    proc = subprocess.Popen([sys.executable, "-m", "anklelang.cli", *argv], env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    workers: set[int] = set()
    try:
        deadline = time.time() + 45
        while time.time() < deadline:
            if (out / "samples.jsonl").exists() and len(_sample_lines(out)) >= 6:
                break
            if proc.poll() is not None:
                pytest.fail("study ended before the kill")
            time.sleep(0.02)
        else:
            pytest.fail("the study did not record 6 samples within 45 s")
        workers = _descendants(proc.pid)
        assert len(workers) >= 2, "the study should run a pool of 2 worker processes"
        os.kill(proc.pid, signal.SIGKILL)  # the parent only, as the OOM killer does: no clean-up runs
        proc.wait()
        assert len(_sample_lines(out)) < 60, "the kill must land mid-run"
        deadline = time.time() + 5  # a worker notices within 0.5 s; allow for a loaded machine
        while True:
            survivors = sorted(p for p in _processes() if p in workers)
            if not survivors or time.time() > deadline:
                break
            time.sleep(0.1)
        assert survivors == [], f"worker processes {survivors} outlived their killed study by 5 s"
    finally:
        kill_leftovers(workers, proc)

"""docs/tutorial.md runs: every `$ ` command, in order, in a temporary copy of the repository.

The tutorial's commands are the real ones (1000 samples, fine steps, the simulator behind
every study); run as written they take hours.  This test keeps their order, options and
outputs but makes them small.  Rewrite rules (`rewrite` below), applied per command:

* `make install` is skipped: the test already runs inside the installed venv, whose `bin`
  is put first on PATH so `anklec` and `python` are the venv's.
* `anklec run ...`: `--step-deg 10` is appended (rotations in 10 deg steps instead of 0.5).
* `anklec study ...`: `--samples N` becomes `--samples 24` (the sensitivity regression needs
  more samples than its 20 variables + 1); `--workers N` becomes `--workers 0`; the developer
  evaluator `anklelang.studies.synthetic:study_linear` replaces the simulator (a linear function
  of the study's own variables, so the design, store, regression, optimizers, tables, figures
  and report.html all run, in seconds); GA/LM budgets become `--population 2 --generations 1
  --outer 1 --evaluations 6`.
* `python benchmarks/make_twin_recordings.py ...`: `--step-deg 7` is appended.
* `anklec diagnose ...`: `--step-deg 10 --contact-resolution 3 --only load --refit 1
  --recalibrate none --holdout none` (one small family of candidates, no toe re-fit), and its
  recordings cut to their first two cases (`two_cases`, written beside the original): the four
  Table 13 cases cost 488 s CPU since the continuation refits (session 5), two cost 181 s and run
  every step of the command the same way.

Paths in the commands are relative to the repository root; the test copies specs/, meshes/,
data/, benchmarks/ and docs/ into a temporary folder and runs there, so nothing is written
into the working tree.  After the commands of each step, every file named on that step's
"Outputs:" line must exist.
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"
COPY = ("specs", "meshes", "data", "benchmarks", "docs")
SYNTHETIC = "anklelang.studies.synthetic:study_linear"


def tutorial_steps(text: str) -> list[tuple[list[str], list[str]]]:
    """[(commands, outputs)] in document order: `$ ` lines of console blocks and the
    backticked paths of the "Outputs:" line that follows them."""
    steps: list[tuple[list[str], list[str]]] = []
    cmds: list[str] = []
    in_console = False
    for line in text.splitlines():
        if line.startswith("```"):
            in_console = line.strip() == "```console" if not in_console else False
            continue
        if in_console and line.startswith("$ "):
            cmds.append(line[2:].strip())
        elif not in_console and line.startswith("Outputs:"):
            steps.append((cmds, re.findall(r"`([^`]+)`", line)))
            cmds = []
    if cmds:
        steps.append((cmds, []))
    return steps


def _set_option(args: list[str], name: str, value: str) -> list[str]:
    if name in args:
        i = args.index(name)
        return args[:i + 1] + [value] + args[i + 2:]
    return args + [name, value]


def two_cases(work: Path, data: str) -> str:
    """A copy of the recordings `data` (relative to `work`) with only its first two cases."""
    src = work / data
    lines = src.read_text().splitlines(keepends=True)
    cases: list[str] = []
    for line in lines[1:]:
        case = line.split(",", 1)[0]
        if case not in cases:
            cases.append(case)
    keep = [lines[0]] + [ln for ln in lines[1:] if ln.split(",", 1)[0] in cases[:2]]
    out = src.with_name(src.stem + ".two_cases.csv")
    out.write_text("".join(keep))
    return str(out.relative_to(work))


def rewrite(cmd: str) -> list[str] | None:
    """The small version of one tutorial command (None = skip); see the module docstring."""
    args = shlex.split(cmd)
    if args[:2] == ["make", "install"]:
        return None
    if args[:2] == ["anklec", "run"]:
        return _set_option(args, "--step-deg", "10")
    if args[:2] == ["anklec", "study"]:
        if "--samples" in args:
            args = _set_option(args, "--samples", "24")
        args = _set_option(args, "--workers", "0")
        args = _set_option(args, "--evaluator", SYNTHETIC)
        for opt, v in (("--population", "2"), ("--generations", "1"), ("--outer", "1"), ("--evaluations", "6")):
            args = _set_option(args, opt, v)
        return args + ["--quiet"]
    if args[:2] == ["python", "benchmarks/make_twin_recordings.py"]:
        return _set_option(args, "--step-deg", "7")
    if args[:2] == ["anklec", "diagnose"]:
        for opt, v in (("--step-deg", "10"), ("--contact-resolution", "3"), ("--only", "load"),
                       ("--refit", "1"), ("--recalibrate", "none"), ("--holdout", "none")):
            args = _set_option(args, opt, v)
        return args
    return args


def test_tutorial_parses_into_steps_with_outputs():
    steps = tutorial_steps(TUTORIAL.read_text())
    cmds = [c for s, _ in steps for c in s]
    assert cmds[0] == "make install" and len(cmds) >= 12
    assert all(c.split()[0] in ("make", "anklec", "python") for c in cmds)
    # every step but the first two (install, check) names outputs under out/ or docs/
    assert all(outs and all(o.startswith(("out/", "docs/")) for o in outs) for _, outs in steps[2:])
    # the figures the tutorial embeds are committed
    for img in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", TUTORIAL.read_text()):
        assert (TUTORIAL.parent / img).is_file(), img


def test_rewrite_rules():
    assert rewrite("make install") is None
    assert rewrite("anklec run specs/refined.ankle -p ER30 -o out/x")[-2:] == ["--step-deg", "10"]
    s = rewrite("anklec study specs/refined.ankle sensitivity -o out/s --samples 1000 --workers 2")
    assert s[s.index("--samples") + 1] == "24" and s[s.index("--workers") + 1] == "0"
    assert s[s.index("--evaluator") + 1] == SYNTHETIC and s.count("--samples") == 1
    d = rewrite("anklec diagnose specs/refined.ankle --data d.csv -o out/d --step-deg 2")
    assert d[d.index("--step-deg") + 1] == "10" and d.count("--step-deg") == 1


def test_two_cases_keeps_the_header_and_the_first_two_cases(tmp_path):
    (tmp_path / "d.csv").write_text("case,v\nA,1\nB,2\nA,3\nC,4\n")
    out = two_cases(tmp_path, "d.csv")
    assert (tmp_path / out).read_text() == "case,v\nA,1\nB,2\nA,3\n"


def _small(work: Path, cmd: str) -> list[str] | None:
    args = rewrite(cmd)
    if args is not None and args[:2] == ["anklec", "diagnose"]:
        args = _set_option(args, "--data", two_cases(work, args[args.index("--data") + 1]))
    return args


def _reads_shipped_files_only(work: Path, args: list[str], earlier_outputs: set[str]) -> bool:
    """True if the spec and the recordings `args` (a diagnose command) read are in the copied repository
    before any command runs and no earlier step lists them as its output: it can run beside those steps."""
    inputs = [args[2]] + ([args[args.index("--data") + 1]] if "--data" in args else [])
    return all((work / p).is_file() and p not in earlier_outputs for p in inputs)


@pytest.mark.slow
def test_every_tutorial_command_runs_and_writes_its_outputs(tmp_path):
    """Every command in document order, except that the last step's diagnosis (the most expensive
    command: ~3/4 of this test's CPU) starts first, beside the others, when it reads only shipped
    files: the suite's two processes then share it instead of one waiting for it at the end."""
    work = tmp_path / "repo"
    for name in COPY:
        shutil.copytree(ROOT / name, work / name)
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["MPLBACKEND"] = "Agg"
    steps = tutorial_steps(TUTORIAL.read_text())
    early = None  # (args, process) of the last step's diagnosis, started before the other steps
    last_cmds, _last_outputs = steps[-1]
    if len(last_cmds) == 1 and last_cmds[0].startswith("anklec diagnose "):
        args = _small(work, last_cmds[0])
        if _reads_shipped_files_only(work, args, {o for _c, outs in steps[:-1] for o in outs}):
            log = tmp_path / "diagnose.log"  # a file, not a pipe: nobody reads it while it runs
            with open(log, "w") as fh:
                early = (args, subprocess.Popen(args, cwd=work, env=env, stdout=fh, stderr=subprocess.STDOUT))
    try:
        for i, (cmds, outputs) in enumerate(steps):
            for cmd in cmds:
                if early is not None and i == len(steps) - 1:
                    args, proc = early
                    proc.wait(timeout=900)
                    assert proc.returncode == 0, f"{' '.join(args)}\n{log.read_text()[-6000:]}"
                    continue
                args = _small(work, cmd)
                if args is None:
                    continue
                proc = subprocess.run(args, cwd=work, env=env, capture_output=True, text=True, timeout=900)
                assert proc.returncode == 0, f"{' '.join(args)}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
            missing = [o for o in outputs if not (work / o).exists()]
            assert not missing, f"after {cmds}: missing {missing}"
    finally:
        if early is not None and early[1].poll() is None:
            early[1].kill()
            early[1].wait()

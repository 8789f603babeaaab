"""User mistakes at the command line: one clear line (plus a hint), exit 1 (2 for bad usage), no traceback.

Also: a run that cannot converge says where (protocol, phase, step, angle) and why (residual, bone/DOF),
and Ctrl-C ends `anklec run` with exit 130 and one line.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from anklelang.cli import main

ROOT = Path(__file__).resolve().parents[1]

TURN = """
protocol turn {
  phase preload {
    fix tibia
    free talus tx ty tz
    fix talus rx ry rz
    load talus 20 N direction (0, 0, -1)
    duration 1 s; steps 2
  }
  phase rotate {
    rotate talus about (0, 0, 1) angle 10 deg rate 10 deg/s frame tibia
    prescribe talus rz
    steps 5
  }
}
"""


@pytest.fixture(scope="module")
def spec(tmp_path_factory, tiny_spec_files):
    return tiny_spec_files(tmp_path_factory.mktemp("cli"), extra=TURN)


def variant(spec: Path, tmp_path: Path, old: str, new: str, name: str = "variant.ankle") -> Path:
    """A copy of the tiny spec beside its meshes with one text replacement."""
    text = spec.read_text()
    assert old in text
    out = spec.parent / name
    out.write_text(text.replace(old, new))
    return out


def cli(capsys, *argv) -> tuple[int, str]:
    """(exit code, stderr) of `anklec ARGV` run in-process; never a traceback."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "internal error" not in err, err
    return rc, err


def error_lines(err: str) -> list[str]:
    """The non-empty stderr lines, without the one-line notice that the numba kernels are compiling
    (printed first whenever the kernel cache is stale: progress, not a part of the error) and without the
    spec's own warnings `anklec run` prints first, one line each (`warning: FILE:LINE:COL: ...`)."""
    from anklelang.kernel_cache import MESSAGE

    return [line for line in err.splitlines() if line.strip() and line.strip() != MESSAGE
            and not re.match(r"warning: \S+:\d+:\d+: ", line)]


# -- top level -------------------------------------------------------------------------------------

def test_no_command_is_a_usage_error_with_a_hint(capsys):
    rc, err = cli(capsys)
    assert rc == 2
    assert "no command given" in err and "anklec --help" in err


def test_unknown_command_is_a_usage_error(capsys):
    rc, err = cli(capsys, "simulate")
    assert rc == 2 and "invalid choice: 'simulate'" in err


@pytest.mark.parametrize("command", ["check", "compile", "fmt", "run", "export", "check-deck", "study",
                                     "diagnose", "view"])
def test_help_of_every_command(capsys, command):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert "usage: anklec" in capsys.readouterr().out


# -- run: options and output directory --------------------------------------------------------------

@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf", "abc"])
def test_run_step_deg_must_be_a_positive_number(capsys, spec, tmp_path, value):
    rc, err = cli(capsys, "run", spec, "-p", "turn", "--step-deg", value, "-o", tmp_path / "o")
    assert rc == 2 and "--step-deg" in err
    assert not (tmp_path / "o").exists()


def test_run_step_deg_that_makes_millions_of_steps_is_refused(capsys, spec, tmp_path):
    rc, err = cli(capsys, "run", spec, "-p", "turn", "--step-deg", "1e-9", "-o", tmp_path / "o")
    assert rc == 1
    assert "phase 'rotate' of protocol 'turn'" in err and "--step-deg 1" in err


def test_run_unknown_driver_is_a_usage_error(capsys, spec, tmp_path):
    rc, err = cli(capsys, "run", spec, "--driver", "fast", "-o", tmp_path / "o")
    assert rc == 2 and "invalid choice: 'fast'" in err


def test_run_output_that_is_a_file_fails_before_simulating(capsys, spec, tmp_path, monkeypatch):
    import anklelang.commands.run as run_cmd

    monkeypatch.setattr(run_cmd, "simulate_all", lambda *a, **k: pytest.fail("simulated before the check"))
    afile = tmp_path / "afile"
    afile.write_text("x")
    rc, err = cli(capsys, "run", spec, "-o", afile)
    assert rc == 1 and f"-o {afile}: exists and is not a directory" in err
    rc, err = cli(capsys, "run", spec, "-o", afile / "sub")
    assert rc == 1 and "is a file" in err
    rc, err = cli(capsys, "run", spec, "-o", "")
    assert rc == 1 and "output directory is empty" in err


def test_run_of_a_spec_without_protocols(capsys, spec, tmp_path):
    text = spec.read_text()
    bare = spec.parent / "bare.ankle"
    bare.write_text(text[:text.index("protocol pull")])
    rc, err = cli(capsys, "run", bare, "-o", tmp_path / "o")
    assert rc == 1
    assert error_lines(err) == [f"anklec: error: spec {bare} defines no protocol to run; add a "
                                "`protocol NAME { phase ... }` block (docs/language.md)"]


def test_missing_spec_and_spec_that_is_a_directory(capsys, tmp_path):
    for command in (["run"], ["check"], ["compile"], ["view"]):
        extra = ["-o", tmp_path / "o"] if command == ["run"] else []
        rc, err = cli(capsys, *command, tmp_path / "missing.ankle", *extra)
        assert rc == 1 and "cannot read spec file" in err
        rc, err = cli(capsys, *command, tmp_path, *extra)
        assert rc == 1 and "cannot read spec file" in err


# -- compile / export / check-deck ------------------------------------------------------------------

def test_compile_to_a_directory_or_a_missing_directory(capsys, spec, tmp_path):
    rc, err = cli(capsys, "compile", spec, "-o", tmp_path)
    assert rc == 1 and "is a directory; give a file name" in err
    rc, err = cli(capsys, "compile", spec, "-o", tmp_path / "nope" / "m.json")
    assert rc == 1 and "does not exist" in err
    rc, err = cli(capsys, "compile", spec, "-o", "")
    assert rc == 1 and "file name is empty" in err


def test_export_to_unwritable_paths(capsys, spec, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for target, expected in ((tmp_path, "is a directory"), (afile / "d.k", "is a file, not a directory"),
                             (tmp_path / "nope" / "d.k", "does not exist"), ("", "file name is empty")):
        rc, err = cli(capsys, "export", spec, "-o", target)
        assert rc == 1 and expected in err, (target, err)
        assert len(error_lines(err)) == 1


def test_export_of_a_file_that_is_not_a_model(capsys, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"a": 1}')
    rc, err = cli(capsys, "export", bad, "-o", tmp_path / "d.k")
    assert rc == 1 and len(error_lines(err)) == 1
    assert "not a compiled anklelang model (name: Field required" in err and "anklec compile" in err
    bad.write_text("not json")
    rc, err = cli(capsys, "export", bad, "-o", tmp_path / "d.k")
    assert rc == 1 and len(error_lines(err)) == 1 and "Invalid JSON" in err
    rc, err = cli(capsys, "export", tmp_path, "-o", tmp_path / "d.k")
    assert rc == 1 and "is a directory" in err


def test_check_deck_on_bad_files(capsys, tmp_path):
    rc, err = cli(capsys, "check-deck", tmp_path / "missing.k")
    assert rc == 1 and "no such file" in err and "anklec export" in err
    rc, err = cli(capsys, "check-deck", tmp_path)
    assert rc == 1 and "is a directory" in err
    empty = tmp_path / "empty.k"
    empty.write_text("")
    rc, err = cli(capsys, "check-deck", empty)
    assert rc == 1 and "no *KEYWORD line" in err
    garbage = tmp_path / "garbage.k"
    garbage.write_text("hello world\n*NODE\n1 2 3\n")
    rc, err = cli(capsys, "check-deck", garbage)
    assert rc == 1 and f"{garbage}:1: *KEYWORD: text before *KEYWORD" in err
    binary = tmp_path / "binary.k"
    binary.write_bytes(bytes(range(256)) * 8)
    rc, err = cli(capsys, "check-deck", binary)
    assert rc == 1 and "binary file" in err


# -- view --------------------------------------------------------------------------------------------

def test_view_bad_outputs_and_results(capsys, spec, tmp_path):
    rc, err = cli(capsys, "view", spec, "-o", tmp_path)
    assert rc == 1 and "is a directory" in err
    afile = tmp_path / "afile"
    afile.write_text("x")
    rc, err = cli(capsys, "view", spec, "-o", afile / "v.html")
    assert rc == 1 and "is a file" in err
    rc, err = cli(capsys, "view", spec, "--protocol", "pull", "--results", afile, "-o", tmp_path / "v.html")
    assert rc == 1 and "is a file; give the output folder of `anklec run`" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, err = cli(capsys, "view", spec, "--protocol", "pull", "--results", empty, "-o", tmp_path / "v.html")
    assert rc == 1 and "no kinematics.csv there" in err and "anklec run" in err
    (empty / "kinematics.csv").write_text("a,b\n1,2\n")
    rc, err = cli(capsys, "view", spec, "--protocol", "pull", "--results", empty, "-o", tmp_path / "v.html")
    assert rc == 1 and "missing column(s) protocol" in err
    (empty / "kinematics.csv").write_text("protocol,step,input_deg,bone,yaw_deg,pitch_deg,roll_deg,dx_mm,dy_mm,"
                                         "dz_mm\npush,1,0,talus,0,0,0,0,0,0\n")
    rc, err = cli(capsys, "view", spec, "--protocol", "pull", "--results", empty, "-o", tmp_path / "v.html")
    assert rc == 1 and "no rows for protocol 'pull'" in err and "anklec run" in err
    assert not (tmp_path / "v.html").exists()


def test_view_of_a_spec_without_protocols(capsys, spec, tmp_path):
    text = spec.read_text()
    bare = spec.parent / "bare_view.ankle"
    bare.write_text(text[:text.index("protocol pull")])
    rc, err = cli(capsys, "view", bare, "-o", tmp_path / "v.html")
    assert rc == 0 and (tmp_path / "v.html").is_file()  # the model at neutral
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "kinematics.csv").write_text(
        "protocol,step,input_deg,bone,yaw_deg,pitch_deg,roll_deg,dx_mm,dy_mm,dz_mm\n")
    rc, err = cli(capsys, "view", bare, "--protocol", "pull", "--results", tmp_path / "r", "-o", tmp_path / "w.html")
    assert rc == 1 and "defines no protocol" in err


# -- simulations that cannot converge ------------------------------------------------------------------

def test_static_non_convergence_says_where_and_why(capsys, spec, tmp_path):
    bad = variant(spec, tmp_path, "load talus 20 N direction (0, 0, 1)", "load talus 1e9 N direction (0, 0, 1)",
                  "huge_load.ankle")
    rc, err = cli(capsys, "run", bad, "-p", "pull", "-o", tmp_path / "o", "--no-figures")
    assert rc == 1
    assert re.search(r"^warning: \S+huge_load.ankle:\d+:\d+: load 1e\+09 N is implausibly large", err, re.M), err
    lines = error_lines(err)
    assert len(lines) == 2, err
    msg, hint = lines
    assert msg.startswith("anklec: error: simulation did not converge: protocol 'pull', phase 'preload', step 1")
    assert "relative residual" in msg and "(tolerance 1e-06)" in msg
    assert "largest at talus tz" in msg and "bodies: talus" in msg
    assert "new loads at" in msg and "talus" in msg
    assert hint.startswith("hint: check the loads")
    assert not (tmp_path / "o").exists()


def test_static_non_convergence_in_a_rotate_phase_gives_the_angle(capsys, spec, tmp_path):
    bad = variant(spec, tmp_path, "prescribe talus rz\n", "prescribe talus rz\n    load talus 1e9 N direction (1, 0, 0)\n",
                  "rotate_load.ankle")
    rc, err = cli(capsys, "run", bad, "-p", "turn", "-o", tmp_path / "o", "--no-figures")
    assert rc == 1
    msg = error_lines(err)[0]
    assert "protocol 'turn', phase 'rotate', step 3 (at " in msg and "last converged 0 deg" in msg
    assert "largest at talus" in msg


def test_a_large_prescribed_rotation_is_not_reported_as_drift(spec, tmp_path):
    from anklelang.compiler import compile_file
    from backends.dart import simulate

    big = variant(spec, tmp_path, "angle 10 deg", "angle 170 deg", "big_turn.ankle")
    res = simulate(compile_file(big), "turn", driver="static")
    assert res.value("talus", "yaw") == pytest.approx(170.0, abs=1e-6)


def test_dynamic_divergence_says_where_and_how_far(capsys, spec, tmp_path):
    bad = variant(spec, tmp_path, "load talus 20 N direction (0, 0, 1)", "load talus 1e9 N direction (1, 0, 0)",
                  "side_load.ankle")
    rc, err = cli(capsys, "run", bad, "-p", "pull", "--driver", "dynamic", "-o", tmp_path / "o", "--no-figures")
    assert rc == 1
    msg, hint = error_lines(err)
    assert msg.startswith("anklec: error: simulation did not converge: protocol 'pull', phase 'preload', step ")
    assert ", t = " in msg and "talus" in msg and " mm" in msg
    assert hint.startswith("hint: ")


def test_simulation_error_str_is_one_line():
    from anklelang.results import SimulationError

    e = SimulationError("boom", protocol="P", phase="rotate", step=7, residual=0.5, angle_deg=12.0, last_deg=11.5,
                        dof="talus rz", bodies=("talus",), residual_name="relative residual", tolerance=1e-6)
    assert str(e) == ("protocol 'P', phase 'rotate', step 7 (at 12 deg, last converged 11.5 deg): boom; "
                      "relative residual 0.5 (tolerance 1e-06); largest at talus rz; bodies: talus")


# -- Ctrl-C ---------------------------------------------------------------------------------------------

def test_sigint_during_run_exits_130_with_one_line(spec, tmp_path):
    # 10 deg in 0.00015 deg steps: 66667 load steps (~1 min), far longer than the wait below.
    # SIGINT is reset to its default in the child: a test run started as a background job
    # (`make test &`, nohup) inherits SIGINT ignored, as a shell's background jobs do.
    cmd = [sys.executable, "-m", "anklelang.cli", "run", str(spec), "-p", "turn", "--step-deg", "0.00015",
           "-o", str(tmp_path / "o"), "--no-figures"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(4.0)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert error_lines(err) == ["anklec: interrupted"]
    assert not (tmp_path / "o").exists()


# -- unwritable places and other OS errors -------------------------------------------------------------

def test_unwritable_output_directory_is_refused_before_work(capsys, spec, tmp_path, monkeypatch):
    monkeypatch.setattr(os, "access", lambda *a, **k: False)  # as root every path is writable
    rc, err = cli(capsys, "run", spec, "-o", tmp_path / "o")
    assert rc == 1 and "is not writable; choose a directory you can write to" in err
    rc, err = cli(capsys, "export", spec, "-o", tmp_path / "d.k")
    assert rc == 1 and "is not writable" in err


def test_an_os_error_is_a_one_line_error_not_a_crash(capsys, spec, tmp_path, monkeypatch):
    import anklelang.commands.compile as compile_cmd

    def denied(args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "m.json"))

    monkeypatch.setattr(compile_cmd, "run", denied)
    rc, err = cli(capsys, "compile", spec, "-o", tmp_path / "m.json")
    assert rc == 1
    assert error_lines(err)[0] == f"anklec: error: cannot access {tmp_path / 'm.json'}: Permission denied"
    assert error_lines(err)[1].startswith("hint: ")


def test_view_of_a_spec_with_warnings_prints_them_and_writes_the_page(capsys, spec, tmp_path):
    """`import sys` inside the `-o` suffix branch made sys local to run(): a spec with any warning and an .html
    output ended in an internal error (UnboundLocalError), so `make demo` failed once the reference spec warned."""
    warned = spec.parent / "warned_view.ankle"
    warned.write_text(spec.read_text().replace("load talus 20 N", "load tibia 20 N", 1))  # loads the ground: a warning
    rc, err = cli(capsys, "view", warned, "-o", tmp_path / "v.html")
    assert rc == 0 and "warning:" in err and "ground bone" in err and (tmp_path / "v.html").is_file()

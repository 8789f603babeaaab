"""Seventh audit of bad input (session 12): the bytes of a spec and the files it names.

Two findings: an included file that does not parse (one U+2212 minus sign) was reported 12th among 20
"unknown protocol" errors that only repeated it; and `anklec run` (and study, view, diagnose) printed none of
the spec's warnings, so recordings no `case` line reads, or a data file with a header and no rows, ran
without a word while `anklec check` warned."""
from __future__ import annotations

import re

from anklelang.cli import main
from anklelang.compiler import check_file
from anklelang.tiny_model import tiny_spec_text

CASES_CSV = "case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit,source\n"


def _spec_with_include(tmp_path, tiny_spec_files, included: str):
    spec = tiny_spec_files(tmp_path, extra='include "more.ankle"\n' + """
study s {
  kind sensitivity
  protocol tilt
  vary ligament.A.toe [0, 2] mm
  responses talus.z
  samples 4
  seed 1
}
""")
    (tmp_path / "more.ankle").write_text(included)
    return spec


# the tiny model's `push` protocol under another name, in an included file (push is the template's last block)
TILT = "protocol tilt" + tiny_spec_text().split("protocol push", 1)[1]


def test_an_included_file_that_does_not_parse_is_the_only_error(tmp_path, tiny_spec_files):
    spec = _spec_with_include(tmp_path, tiny_spec_files, TILT.replace("(0, 0, -1)", "(0, 0, \u22121)"))
    model, diags = check_file(spec)
    errors = [d for d in diags if d.is_error]
    assert model is None and len(errors) == 1, [d.message for d in errors]
    (e,) = errors
    assert e.file.endswith("more.ankle") and "U+2212" in e.message and e.line == 6
    assert not [d for d in diags if "unknown protocol" in d.message]


def test_the_same_spec_with_the_include_fixed_compiles(tmp_path, tiny_spec_files):
    """The control: the study's protocol comes from the include, so the error above was the only one."""
    spec = _spec_with_include(tmp_path, tiny_spec_files, TILT)
    model, diags = check_file(spec)
    assert model is not None and not [d for d in diags if d.is_error]


def _with_data(tmp_path, tiny_spec_files, rows: str):
    (tmp_path / "rec.csv").write_text(CASES_CSV + rows)
    return tiny_spec_files(tmp_path, extra='data rec {\n  file "rec.csv"\n  case PULL -> pull\n}\n')


def test_run_prints_the_spec_warning_about_recordings_nothing_reads(tmp_path, tiny_spec_files, capsys):
    spec = _with_data(tmp_path, tiny_spec_files, "PULL,0,talus,dz,1.0,,,,mm,x\nPUSH,0,talus,dz,-1.0,,,,mm,x\n")
    rc = main(["run", str(spec), "-p", "pull", "--no-figures", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 0
    assert re.search(r"^warning: \S+tiny.ankle:\d+:\d+: data 'rec': recorded case\(s\) PUSH in rec.csv have no "
                     r"`case` line", err, re.M), err


def test_run_prints_the_spec_warning_about_a_data_file_without_rows(tmp_path, tiny_spec_files, capsys):
    spec = _with_data(tmp_path, tiny_spec_files, "")
    rc = main(["run", str(spec), "-p", "pull", "--no-figures", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 0 and re.search(r"^warning: .*rec.csv has a header but no recordings", err, re.M), err


def test_run_of_a_spec_without_warnings_prints_none(tmp_path, tiny_spec_files, capsys):
    spec = _with_data(tmp_path, tiny_spec_files, "PULL,0,talus,dz,1.0,,,,mm,x\n")
    assert main(["run", str(spec), "-p", "pull", "--no-figures", "-o", str(tmp_path / "out")]) == 0
    assert "warning:" not in capsys.readouterr().err

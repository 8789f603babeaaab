"""report.html of `anklec run`: model summary, per-protocol tables, convergence, figures, links."""
from __future__ import annotations

import csv
import html
import re

import pytest

from conftest import tiny_study_block


@pytest.fixture(scope="module")
def tiny_spec(tmp_path_factory, tiny_spec_files):
    # ligament B differs from A (3 fibers, 0.7 mm toe) so the report's ligament rows can be told apart
    return tiny_spec_files(tmp_path_factory.mktemp("tiny"), b_fibers=3, b_toe=0.7)


def _rows(page: str, first_cell: str) -> list[list[str]]:
    """Table rows of the page whose first cell is `first_cell` (cells as text)."""
    out = []
    for tr in re.findall(r"<tr>(.*?)</tr>", page, flags=re.S):
        cells = [html.unescape(c).strip() for c in re.findall(r"<t[dh]>(.*?)</t[dh]>", tr, flags=re.S)]
        if cells and cells[0] == first_cell:
            out.append(cells)
    return out


@pytest.fixture(scope="module")
def compared_run(tiny_spec, tmp_path_factory):
    import os

    from anklelang.cli import main

    out = tmp_path_factory.mktemp("run") / "out"
    old = os.environ.get("ANKLELANG_CACHE")
    os.environ["ANKLELANG_CACHE"] = str(out.parent / "cache")
    try:
        assert main(["run", str(tiny_spec), "--compare", str(tiny_spec), "-o", str(out)]) == 0
    finally:
        if old is None:
            os.environ.pop("ANKLELANG_CACHE", None)
        else:
            os.environ["ANKLELANG_CACHE"] = old
    return out


def test_report_summarises_the_model(compared_run):
    page = (compared_run / "report.html").read_text()
    a, = [r for r in _rows(page, "A") if len(r) == 7]  # the ligament table (not the force tables)
    b, = [r for r in _rows(page, "B") if len(r) == 7]
    # ligament, group, bones, fibers, toe, k, l0: fiber counts and toes as declared
    assert a[1] == "other" and a[3] == "4" and a[4] == "0.50" and a[5] == "20.0"
    assert b[3] == "3" and b[4] == "0.70"
    l0 = float(a[6].split()[0])
    assert 2.0 < l0 < 4.0  # sites 3 mm apart in z on the two surfaces
    block = [r for r in _rows(page, "block") if len(r) == 5]
    assert block and block[0][2] == "bony"


def test_report_convergence_matches_loads_csv(compared_run):
    page = (compared_run / "report.html").read_text()
    with open(compared_run / "loads.csv") as fh:
        loads = [r for r in csv.DictReader(fh)]
    for proto in ("pull", "push"):
        rows = [r for r in loads if r["protocol"] == proto]
        its = [int(r["iterations"]) for r in rows]
        conv = [r for r in _rows(page, "tiny") if r[1] == proto]
        assert conv, f"no convergence row for {proto}"
        row = conv[0]
        assert row[2] == "yes" and int(row[3]) == len(rows) and int(row[4]) == sum(its)
        assert int(row[6]) == max(its)
        assert float(row[7]) == pytest.approx(max(float(r["residual"]) for r in rows), rel=0.02)
    # the baseline's rows are labelled as such
    assert [r for r in _rows(page, "tiny (baseline)") if r[1] == "push"]


def test_report_has_protocol_tables_figures_and_links(compared_run):
    page = (compared_run / "report.html").read_text()
    assert "<h2>pull</h2>" in page and "<h2>push</h2>" in page and "tiny (baseline): push" in page
    import json

    talus = [r for r in _rows(page, "talus") if len(r) == 7]  # kinematics tables: bone + 6 values
    assert len(talus) == 4  # pull, push, and both again for the baseline
    dz = json.loads((compared_run / "summary.json").read_text())["protocols"]["pull"]["kinematics"]["talus"]["dz_mm"]
    assert dz > 0.1 and float(talus[0][6]) == pytest.approx(dz, abs=0.006)  # pull lifts the talus
    for name in ("kinematics.csv", "loads.csv", "summary.json", "baseline/ligaments.csv"):
        assert f'href="{name}"' in page
    figs = re.findall(r'<img src="([^"]+)"', page)
    assert "fig24_ligament_forces.png" in figs
    assert all((compared_run / f).is_file() for f in figs)


def test_report_opens_with_results_and_says_each_note_once(compared_run):
    """The figures came after the model's description and a wall of every protocol's notes, which the
    protocol sections then repeated: now figures before the model, and each driver note once."""
    page = (compared_run / "report.html").read_text()
    heads = re.findall(r"<h2>(.*?)</h2>", page)
    assert heads.index("Figures") < heads.index("pull") < heads.index("Model") < heads.index("Convergence")
    bodies = dict(zip(heads, re.split(r"<h2>.*?</h2>", page)[1:]))
    assert 'class="note"' in bodies["pull"], "the run's driver notes (friction) are missing from its section"
    assert 'class="note"' not in bodies["Convergence"], "the notes are repeated under Convergence"


def test_a_failing_report_does_not_hide_the_results(tiny_spec, tmp_path, monkeypatch, capsys):
    import anklelang.run_report as rr
    from anklelang.cli import main

    def broken(*a, **k):
        raise RuntimeError("template exploded")

    monkeypatch.setenv("ANKLELANG_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(rr, "prepare_run_report", broken)
    out = tmp_path / "o"
    assert main(["run", str(tiny_spec), "-p", "push", "--no-figures", "-o", str(out)]) == 0
    assert (out / "summary.json").is_file() and not (out / "report.html").exists()
    assert "report.html not written: template exploded" in capsys.readouterr().err


# -- report.html of `anklec study` (anklelang/study_report.py) -----------------------------------
STUDY_BLOCK = tiny_study_block(samples=8)


def test_study_writes_report_with_its_markdown_tables(tiny_spec, tmp_path):
    from anklelang.cli import main

    spec = tiny_spec.parent / "tiny_study.ankle"
    spec.write_text(tiny_spec.read_text() + STUDY_BLOCK)
    out = tmp_path / "sens"
    dev = ["--workers", "0", "--quiet", "--evaluator", "anklelang.studies.synthetic:study_linear"]
    assert main(["study", str(spec), "sens", "-o", str(out), *dev]) == 0
    page = (out / "report.html").read_text()
    assert "sensitivity study &#39;sens&#39;" in page or "sensitivity study 'sens'" in page
    assert "ligament.A.toe [0, 2]" in page
    # the regression results in sensitivity.csv appear as links, the markdown tables as HTML tables
    assert 'href="sensitivity.csv"' in page and 'href="tables.md"' in page
    with open(out / "sensitivity.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["response"] for r in rows} == {"talus.z", "talus.x"}
    md_tables = (out / "tables.md").read_text().count("\n|---") + (out / "tables.md").read_text().count("\n| ---")
    assert md_tables >= 1 and page.count("<table>") >= md_tables
    figs = re.findall(r'<img src="([^"]+)"', page)
    assert "figure26.png" in figs and all((out / f).is_file() for f in figs)


def test_markdown_section_parses_tables_and_text(tmp_path):
    from anklelang.study_report import markdown_section

    p = tmp_path / "x.md"
    p.write_text("# Title here\n\nSome text\nwrapped.\n\n| a | b |\n|---|---:|\n| 1 | 2 |\n| 3 | 4 |\n\nAfter.\n")
    s = markdown_section(p)
    assert s.heading == "Title here (x.md)"
    assert s.notes == ["Some text wrapped.", "After."]
    assert len(s.tables) == 1 and s.tables[0].columns == ["a", "b"] and s.tables[0].rows == [["1", "2"], ["3", "4"]]

"""What a reader of `make demo` sees first: end-of-protocol table and figures with many protocols.

A 14-protocol run (specs/optimized.ankle) printed 'DF20…' for two different protocols, cut forces to
'1057…', gave four pairs of protocols one colour, and laid a 14-entry legend over fig. 23's curves."""
from types import SimpleNamespace

import pytest

from anklelang import figures
from anklelang.commands.run import _table
from anklelang.results import RunResult

NAMES = ["ER21", "IR25", "EV11", "DF17", "EV11_ER21", "DF17_ER23", "ER30_sens", "ER30", "DF20_ER30",
         "EV20_ER30", "DF20_EV20_ER30", "ER30_P500", "DF20", "EV20"]


def _run(name: str, k: int) -> RunResult:
    kin, loads, ligs = [], [], []
    for s in range(1, 11):
        a = 3.0 * s
        for bone in ("talus", "fibula"):
            kin.append({"step": s, "bone": bone, "phase": "er", "input_deg": a, "yaw_deg": 0.5 * a + k,
                        "pitch_deg": 0.1 * a - k, "roll_deg": -0.05 * a * k, "dx_mm": 0.0, "dy_mm": 0.0,
                        "dz_mm": 0.0})
        loads.append({"step": s, "phase": "er", "input_deg": a, "moment_Nm": 0.1 * a * (k + 1)})
        ligs.append({"step": s, "ligament": "CT", "input_deg": a, "force_N": 100.0 * s + 1057.3 * k,
                     "elongation_mm": 0.1 * s})
    return RunResult(name, "static", kinematics=kin, ligaments=ligs, loads=loads, driver_seconds=0.5)


@pytest.fixture
def runs():
    return {n: _run(n, k) for k, n in enumerate(NAMES)}


def test_every_protocol_of_a_run_has_its_own_colour_and_line_style():
    styles = [tuple(sorted(figures.protocol_colour(k).items())) for k in range(len(NAMES))]
    assert len(set(styles)) == len(NAMES)


def test_a_many_protocol_legend_does_not_cover_any_panel(runs, tmp_path, monkeypatch):
    caught = {}
    real = figures.save_figure

    def keep(fig, path, rect=None):
        caught["fig"] = fig
        fig.tight_layout(rect=rect)
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        caught["legend"] = [lg.get_window_extent(r) for ax in fig.axes if (lg := ax.get_legend())]
        caught["axes"] = [ax.get_window_extent(r) for ax in fig.axes]
        return real(fig, path, rect)

    monkeypatch.setattr(figures, "save_figure", keep)
    figures.bone_figure(tmp_path, runs, None, "talus", "orientation", labels=("optimized", "baseline"))
    (legend,) = caught["legend"]
    lines = [ln for ax in caught["fig"].axes for ln in ax.get_lines()]
    assert len({(ln.get_color(), ln.get_linestyle()) for ln in lines}) == len(NAMES)
    for box in caught["axes"]:
        assert not legend.overlaps(box), "the legend lies over a panel's curves"


def test_end_table_prints_whole_protocol_names_and_forces(runs):
    from rich.console import Console

    model = SimpleNamespace(name="optimized", studies=[], ground="tibia",
                            bones=[SimpleNamespace(name=b) for b in ("tibia", "fibula", "talus")])
    console = Console(record=True, width=112)
    _table(model, runs, None, console)
    text = console.export_text()
    for name in NAMES:
        assert any(line.split()[:1] == [name] for line in text.splitlines()), name
    assert "…" not in text
    assert str(round(100.0 * 10 + 1057.3 * NAMES.index("DF20_EV20_ER30"))) in text

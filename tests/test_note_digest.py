"""The run's notes on screen: one line per kind of note (anklelang/note_digest.py), every note in OUT/notes.txt."""
from __future__ import annotations

from types import SimpleNamespace as NS

from rich.console import Console

from anklelang.commands.run import _print_notes
from anklelang.note_digest import digest, kind_of

PEN = ("warning: bone '{a}' ends {d} mm inside '{b}' outside the cartilage layers of contact 'subtalar' (static run; "
       "{n} surface points deeper than 0.3 mm)")
FRIC = "friction: Coulomb mu 0.05 at 10 contact sides (stick up to 0.05 mm slip), {w} N*mm dissipated"
SNAP = "snap-through in phase '{ph}' (step {s}, at 50% of the phase): the free bones moved up to {m} mm"
NAMES = {"talus", "calcaneus", "subtalar"}


def test_notes_that_differ_in_numbers_are_one_kind_shown_where_largest():
    notes = {"ER30": [PEN.format(a="talus", b="calcaneus", d="0.50", n=4), FRIC.format(w=114)],
             "EV20": [PEN.format(a="talus", b="calcaneus", d="1.50", n=11), FRIC.format(w=1372)],
             "DF20": [FRIC.format(w=170)]}
    kinds = digest(notes, NAMES)
    assert len(kinds) == 2
    pen, fric = kinds
    assert pen.protocol == "EV20" and "1.50 mm" in pen.text and [p for p, _ in pen.others] == ["ER30"]
    assert fric.protocol == "EV20" and "1372" in fric.text and [p for p, _ in fric.others] == ["ER30", "DF20"]


def test_another_bone_is_another_kind_another_phase_is_not():
    a = PEN.format(a="talus", b="calcaneus", d="0.5", n=1)
    b = PEN.format(a="calcaneus", b="talus", d="0.5", n=1)
    assert kind_of(a, frozenset(NAMES)) != kind_of(b, frozenset(NAMES))
    s1, s2 = SNAP.format(ph="rotate", s=57, m=0.04), SNAP.format(ph="evert", s=8, m=0.16)
    assert kind_of(s1, frozenset(NAMES)) == kind_of(s2, frozenset(NAMES))


def test_the_run_prints_each_kind_once_and_writes_every_note(tmp_path):
    results = {p: NS(protocol=p, notes=[FRIC.format(w=w)]) for p, w in (("ER30", 795.1), ("DF20", 169.8), ("EV20", 312.3))}
    results["EV20"].notes.append("warning: bone 'fibula' ends in a flat valley (static run)")
    model = NS(bones=[NS(name="fibula")], contacts=[], ligaments=[])
    console = Console(record=True, width=400)
    _print_notes(console, model, results, None, tmp_path)
    screen = console.export_text().splitlines()
    assert len(screen) == 3, screen  # friction once, the valley once, where the rest is
    assert screen[0].startswith("ER30 and 2 more (DF20, EV20): friction:") and "795.1 N*mm" in screen[0]
    assert screen[1].startswith("EV20: warning: bone 'fibula'")
    assert str(tmp_path / "notes.txt") in screen[2] and "4 in all" in screen[2]
    written = (tmp_path / "notes.txt").read_text().splitlines()
    assert len(written) == 4 and "DF20: friction: Coulomb mu 0.05 at 10 contact sides (stick up to 0.05 mm slip), 169.8" in written[1]


def test_no_notes_prints_and_writes_nothing(tmp_path):
    console = Console(record=True)
    _print_notes(console, NS(bones=[], contacts=[], ligaments=[]), {"P": NS(protocol="P", notes=[])}, None, tmp_path)
    assert console.export_text() == "" and not (tmp_path / "notes.txt").exists()


def test_a_run_without_notes_leaves_no_earlier_runs_notes(tmp_path):
    (tmp_path / "notes.txt").write_text("ER30: friction: an earlier run's note\n")
    _print_notes(Console(record=True), NS(bones=[], contacts=[], ligaments=[]), {"P": NS(protocol="P", notes=[])},
                 None, tmp_path)
    assert not (tmp_path / "notes.txt").exists()

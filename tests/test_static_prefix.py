"""The static driver's prefix store (backends/dart/prefix.py): protocols of one model that open with the
same phases restore them instead of running them again, and give exactly the rows of a fresh run."""
from __future__ import annotations

import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TABLE12 = ["ER30", "DF20_ER30", "EV20_ER30", "DF20_EV20_ER30"]  # the preload, and DF20 for two of them
COARSE = {"step_deg": 10.0}


@pytest.fixture(scope="module")
def refined():
    from anklelang.compiler import compile_file

    return compile_file(os.path.join(ROOT, "specs", "refined.ankle"))  # gravity, friction, 4 protocols


def _fm(model):
    from anklelang.physics.forces import ForceModel

    return ForceModel(model, contact_resolution=3.0)


def _tables(run) -> str:
    """Every row of every table, floats exactly (repr: a contact out of reach has a NaN gap, NaN != NaN)."""
    return repr({t: getattr(run, t) for t in ("kinematics", "ligaments", "contacts", "loads")})


def test_restored_openings_give_the_rows_of_fresh_runs(refined):
    from backends.dart import simulate
    from backends.dart.prefix import PrefixStore

    store = PrefixStore()
    shared = _fm(refined)
    restored = {p: simulate(refined, p, force_model=shared, prefix_store=store, **COARSE) for p in TABLE12}
    # ER30 runs the preload; DF20_ER30 and EV20_ER30 restore it; DF20_EV20_ER30 restores preload + DF20
    assert store.hits == 1 + 1 + 2
    for p in TABLE12:
        fresh = simulate(refined, p, force_model=_fm(refined), **COARSE)  # its own force model, from the start
        assert _tables(restored[p]) == _tables(fresh), p  # every value, bit for bit (the moments too)
        assert restored[p].notes == fresh.notes, p
    # the reaction moment of the restored preload is read about the protocol's own first axis
    er, ev = (next(r["moment_Nm"] for r in restored[p].loads if r["step"] == 5) for p in ("ER30", "EV20_ER30"))
    assert er != ev


def test_only_the_same_opening_is_restored(refined):
    from backends.dart import simulate
    from backends.dart.prefix import PrefixStore

    store = PrefixStore()
    fm = _fm(refined)
    simulate(refined, "ER30", force_model=fm, prefix_store=store, **COARSE)
    simulate(refined, "ER30", force_model=fm, prefix_store=store, friction=0.0, **COARSE)  # other friction
    assert store.hits == 0
    # another rotate step leaves the preload (its steps are the phase's own) the same: restored
    last = simulate(refined, "EV20_ER30", force_model=fm, prefix_store=store, step_deg=5.0, rows="last")
    assert store.hits == 1
    fresh = simulate(refined, "EV20_ER30", force_model=_fm(refined), step_deg=5.0, rows="last")
    assert _tables(last) == _tables(fresh)

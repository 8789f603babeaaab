"""benchmarks/calculix_static_variants.py builds each variant it names (a benchmark's variants, on the box pair).

Session 15's deck variants: `deck` (the deck's slave nodes against its raised shells as ccx reads them),
`deck_shells` (the static samples against those shells), `deck_nodes` (the deck's nodes and class T on the static
driver's own field) and `deck_nodes_own_T` (the same with each node's own T).  The last two were built as `deck`:
their runs measured the deck's shells again under another name."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from backends.calculix.deck import export_deck
from test_calculix import box_contact_model

ROOT = Path(__file__).resolve().parents[1]


def test_each_deck_variant_is_the_surface_it_names(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import calculix_static_variants as V
    from calculix_surface_fields import DeckShellField

    from anklelang.physics.forces import ForceModel

    model = box_contact_model(tmp_path)
    dome = model.layer("dome")
    thick = [0.7 + 0.6 * (x + 4.75) / 9.5 for x, _y, _z in dome.points]  # several thickness classes
    model = model.model_copy(update={"cartilage": [l if l.name != "dome" else l.model_copy(update={"thickness": thick})
                                                   for l in model.cartilage]})
    deck = tmp_path / "box.inp"
    export_deck(model, "P", deck)
    own = {s.contact + str(s.bone_a): s for s in ForceModel(model, contact_resolution=None).sides if s.law is not None}

    def cartilage(variant):
        return [s for s in V.force_model(model, variant, deck).sides if s.law is not None]

    assert all(isinstance(s.sdf, DeckShellField) for s in cartilage("deck"))
    shells = cartilage("deck_shells")  # the static samples on the deck's shells
    assert all(isinstance(s.sdf, DeckShellField) for s in shells)
    assert all(np.array_equal(s.local_points, own[s.contact + str(s.bone_a)].local_points) for s in shells)
    deck_sides = cartilage("deck")
    for variant in ("deck_nodes", "deck_nodes_own_T"):  # the deck's nodes on the static driver's own field
        sides = cartilage(variant)
        assert len(sides) == len(deck_sides)
        assert not any(isinstance(s.sdf, DeckShellField) for s in sides), variant
        for s, d in zip(sides, deck_sides):
            assert np.array_equal(s.local_points, d.local_points)
    classes = np.concatenate([s.thickness for s in cartilage("deck_nodes")])
    mine = np.concatenate([s.thickness for s in cartilage("deck_nodes_own_T")])
    static_T = np.concatenate([s.thickness for s in own.values()])
    assert np.isin(mine, static_T).all() and not np.isin(classes, static_T).all()  # own T, not the class means

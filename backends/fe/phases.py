"""A protocol as a sequence of time windows with the DOF state of every bone in each.

Both decks run the phases back to back: LS-DYNA as birth/death windows of one
explicit run, CalculiX as one *STEP per phase.  A phase lasts its `duration`; a
rotation phase without one lasts angle / rate.
"""
from __future__ import annotations

from anklelang.model import Model, Protocol


def phase_windows(protocol: Protocol) -> list[tuple[str, float, float]]:
    """(phase name, start time s, end time s) of each phase, back to back from t = 0."""
    windows, t = [], 0.0
    for ph in protocol.phases:
        duration = ph.duration
        if duration <= 0 and ph.rotation is not None:
            duration = abs(ph.rotation.angle) / ph.rotation.rate
        windows.append((ph.name, t, t + duration))
        t += duration
    return windows


def dof_states(model: Model, protocol: Protocol) -> dict[str, list[tuple[str, ...]]]:
    """bone -> one 6-tuple of 'free'/'fixed' (DOF_NAMES order) per phase; unnamed bones are free."""
    return {b.name: [tuple(ph.dofs.get(b.name, ("free",) * 6)) for ph in protocol.phases]
            for b in model.bones}

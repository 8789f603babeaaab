"""DART backend: run protocols of a compiled Model with the static or dynamic driver.

    simulate(model, "ER30", driver="static")  -> RunResult

The static driver (backends.dart.static) solves quasi-static equilibrium per load
step; the dynamic driver (backends.dart.dynamic) integrates the bones in time.
Both compute ligament and contact forces with anklelang.physics.forces.ForceModel
and express the bone poses through the World of backends.dart.world.
"""
from __future__ import annotations

from anklelang.model import Model
from anklelang.results import RunResult

DRIVERS = ("static", "dynamic")


def simulate(model: Model, protocol: str, driver: str = "static", **options) -> RunResult:
    """Run one protocol; `options` go to the driver (see StaticOptions / run_dynamic).

    Pass `force_model=ForceModel(model)` to share the contact distance fields
    between several protocols of one model.
    """
    if driver not in DRIVERS:
        raise ValueError(f"unknown driver {driver!r} (expected one of {', '.join(DRIVERS)})")
    if protocol not in {p.name for p in model.protocols}:
        known = ", ".join(p.name for p in model.protocols) or "none"
        raise KeyError(f"model {model.name!r} has no protocol {protocol!r} (protocols: {known})")
    if driver == "static":
        from backends.dart.static import run_static

        return run_static(model, protocol, **options)
    from backends.dart.dynamic import run_dynamic

    return run_dynamic(model, protocol, **options)

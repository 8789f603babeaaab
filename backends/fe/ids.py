"""The deck's ID scheme: readable, stable blocks so a deck can be read by eye.

Parts: bones 1-99 (model order), cartilage layers 101-199, ligaments and IOM
sheets 201-299.  Nodes and elements of a part are part_id * 100000 + k
(k = 1, 2, ...), so node 300017 is vertex 17 of bone part 3 and element
20100005 is fiber 5 of fiber part 201.
Materials reuse the part ID; sections are 1 (bone shells), 2 (cartilage
solids), 3 (fibers).  Curves: the cartilage material curves 101-199, each
ligament's force curve = its part ID, load ramps 1001+, rotation pulses 2001+,
the zero curve 3001, the gravity curve (constant 1) 3002, centre-of-mass arc velocities 4001+.  Node sets for the
extra nodes of bone part p: set p.  Segment sets for cartilage part c: set c.  Part set 1: the
bones that carry their weight (Model.gravity).
"""
from __future__ import annotations

from anklelang.model import Model

BLOCK = 100_000
BONE_BASE, CARTILAGE_BASE, FIBER_BASE = 0, 100, 200
MAX_PER_GROUP = 99
SEC_SHELL, SEC_SOLID, SEC_DISCRETE = 1, 2, 3
LOAD_CURVE_BASE = 1000
ROTATION_CURVE_BASE = 2000
ZERO_CURVE = 3001
GRAVITY_CURVE = 3002
GRAVITY_PART_SET = 1
ARC_CURVE_BASE = 4000
MOTION_BASE = 0


def bone_part(model: Model, bone: str) -> int:
    names = [b.name for b in model.bones]
    return _checked(BONE_BASE + names.index(bone) + 1, len(names), "bones")


def cartilage_part(model: Model, layer: str) -> int:
    names = [c.name for c in model.cartilage]
    return _checked(CARTILAGE_BASE + names.index(layer) + 1, len(names), "cartilage layers")


def fiber_part(model: Model, owner: str) -> int:
    names = [name for name, _ in model.fiber_sets()]
    return _checked(FIBER_BASE + names.index(owner) + 1, len(names), "ligaments + IOM sheets")


def material_curve(model: Model, material: str) -> int:
    names = [m.name for m in model.materials]
    return _checked(CARTILAGE_BASE + names.index(material) + 1, len(names), "materials")


def entity(part_id: int, k: int) -> int:
    """Node/element ID k (1-based) of a part."""
    if not 1 <= k < BLOCK:
        raise ValueError(f"part {part_id} has more than {BLOCK - 1} nodes or elements")
    return part_id * BLOCK + k


def _checked(pid: int, count: int, what: str) -> int:
    if count > MAX_PER_GROUP:
        raise ValueError(f"the deck's ID scheme holds at most {MAX_PER_GROUP} {what}, model has {count}")
    return pid

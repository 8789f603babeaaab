"""The smallest complete model: a cylinder (ground) and a block joined by two ligaments, with one
contact and two one-phase protocols, its meshes generated.

One builder for what needs a model without the ankle's meshes: the kernel warm-up at install
(`anklelang.kernel_cache`) compiles the force kernels on it, and the tests use it
(tests/conftest.py) for the run report, studies and resuming.
"""
from __future__ import annotations

from pathlib import Path

# A cylinder (ground) and a block joined by two ligaments, with generated meshes (`tiny_spec_files`).
# Ligament B's fiber count and toe are parameters (the run-report tests tell A and B apart by them).
TINY_SPEC_TEMPLATE = """
model tiny {{
  title "a cylinder (ground) and a block joined by two ligaments"
  units mm N s deg
  side right
}}
bone tibia {{ mesh "upper.stl"; frame tibia; ground }}
bone talus {{ mesh "lower.stl"; frame centroid }}
site s1 {{ bone tibia; at (8, 8, 21) mm; width 4 mm; along (1, 0, 0) }}
site s2 {{ bone talus; at (8, 8, 18) mm; width 4 mm; along (1, 0, 0) }}
site s3 {{ bone tibia; at (-8, -8, 21) mm; width 4 mm; along (1, 0, 0) }}
site s4 {{ bone talus; at (-8, -8, 18) mm; width 4 mm; along (1, 0, 0) }}
ligament A {{ group other; origin s1; insertion s2; fibers 4; toe 0.5 mm; stiffness 20 N/mm }}
ligament B {{ group other; origin s3; insertion s4; fibers {b_fibers}; toe {b_toe} mm; stiffness 20 N/mm }}
contact block {{ between talus, tibia }}
protocol pull {{
  phase preload {{
    fix tibia
    free talus tx ty tz
    fix talus rx ry rz
    load talus 20 N direction (0, 0, 1)
    duration 1 s
    steps 4
  }}
}}
protocol push {{
  phase preload {{
    fix tibia
    free talus tz
    fix talus tx ty rx ry rz
    load talus 20 N direction (0, 0, -1)
    duration 1 s
    steps 2
  }}
}}
"""


def tiny_spec_text(b_fibers: int = 4, b_toe: float = 0.5) -> str:
    """The tiny two-ligament spec; ligament B has `b_fibers` fibers and a `b_toe` mm toe region."""
    return TINY_SPEC_TEMPLATE.format(b_fibers=int(b_fibers), b_toe=f"{b_toe:g}")


def tiny_study_block(samples: int) -> str:
    """A sensitivity study on the tiny spec: both toe regions varied, two talus responses."""
    return f"""
study sens {{
  kind sensitivity
  protocol pull
  vary ligament.A.toe [0, 2] mm, ligament.B.toe [0, 2] mm
  responses talus.z, talus.x
  samples {int(samples)}
  seed 3
}}
"""


def write_tiny_spec(directory: Path, b_fibers: int = 4, b_toe: float = 0.5, extra: str = "") -> Path:
    """Write upper.stl (cylinder), lower.stl (block) and tiny.ankle (+ `extra` text) into `directory`."""
    import trimesh

    directory = Path(directory)
    upper = trimesh.creation.cylinder(radius=12, height=60, sections=32)
    upper.apply_translation((0, 0, 50))
    upper.export(directory / "upper.stl")
    lower = trimesh.creation.box(extents=(20, 20, 20))
    lower.apply_translation((0, 0, 8))
    lower.export(directory / "lower.stl")
    spec = directory / "tiny.ankle"
    spec.write_text(tiny_spec_text(b_fibers, b_toe) + extra)
    return spec

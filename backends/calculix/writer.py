"""CalculiX deck text: numbers ccx reads as reals, node and element numbering, wedge Jacobians, rigid tets."""
from __future__ import annotations

import numpy as np


def real(x: float) -> str:
    """A real number ccx reads as one (it takes an entry without a decimal point as an integer/DOF)."""
    text = f"{float(x):.10g}"
    return text if any(c in text for c in ".eEn") else text + "."


class Writer:
    """Deck text plus node and element numbers.

    ccx sizes its arrays by the largest node number, so the LS-DYNA scheme's
    part_id * 100000 + k numbers (up to 3e7) would cost gigabytes: nodes and
    elements are numbered 1, 2, ... in writing order, and each block's comment
    names its part (ids.*_part, shared with the LS-DYNA deck) and number range.
    """

    def __init__(self):
        self.lines: list[str] = []
        self._next_node = self._next_elem = 1

    def new_nodes(self, n: int) -> list[int]:
        out = list(range(self._next_node, self._next_node + n))
        self._next_node += n
        return out

    def new_elements(self, n: int) -> list[int]:
        out = list(range(self._next_elem, self._next_elem + n))
        self._next_elem += n
        return out

    def line(self, *lines: str) -> None:
        self.lines.extend(lines)

    def comment(self, *lines: str) -> None:
        self.lines.extend(f"** {ln}" for ln in lines)

    def nodes(self, rows) -> None:
        self.line("*NODE")
        self.lines.extend(f"{n}, {real(x)}, {real(y)}, {real(z)}" for n, x, y, z in rows)

    def id_list(self, ids_) -> None:
        ids_ = list(ids_)
        for i in range(0, len(ids_), 8):
            self.lines.append(", ".join(str(k) for k in ids_[i:i + 8]))

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def wedge_jacobians(bottom: np.ndarray, top: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """(m, 8) Jacobian determinants of C3D6 wedges (bottom a b c, top a' b' c'): at their six
    corners, then at ccx's two integration points (the centroid at t = -+1/sqrt(3)).

    ccx stops at any element with a non-positive Jacobian, even a rigid one, while
    LS-DYNA's check (cartilage_mesh.hexa_volumes) only asks for a positive volume.  A wedge
    whose top face is small and turned against its bottom can pass all six corners and fail
    at an integration point (ccx refused one in a refined deck with widened layers).
    """
    out = []
    for lo, hi, sign in ((bottom, top, 1.0), (top, bottom, -1.0)):
        for k in range(3):
            a, b, c = (lo[tris[:, (k + j) % 3]] for j in range(3))
            up = hi[tris[:, k]] - a
            out.append(sign * np.einsum("ij,ij->i", np.cross(b - a, c - a), up))
    b0, b1, b2 = (bottom[tris[:, j]] for j in range(3))
    t0, t1, t2 = (top[tris[:, j]] for j in range(3))
    dt = ((t0 - b0) + (t1 - b1) + (t2 - b2)) / 6.0  # d x / d t at r = s = 1/3
    for t in (-1.0 / np.sqrt(3.0), 1.0 / np.sqrt(3.0)):
        dr = (1 - t) / 2 * (b1 - b0) + (1 + t) / 2 * (t1 - t0)
        ds = (1 - t) / 2 * (b2 - b0) + (1 + t) / 2 * (t2 - t0)
        out.append(np.einsum("ij,ij->i", np.cross(dr, ds), dt))
    return np.column_stack(out)


# The rigid elements that carry the deck's contact surfaces are C3D4 tets, one per surface triangle, whose
# face S1 is that triangle and whose fourth node is an existing node of the same body beside it.  ccx 2.20
# rebuilds the matrix structure in every Newton iteration of a step with contact (nonlinmpc keeps icascade
# set when ncont > 0) and maps every element's stiffness through the rigid-body MPCs of its nodes, so the cost
# of an iteration grows with the elements' (DOFs)^2: 12 for a tet against 18 for the C3D6 wedge the deck
# wrote until session 13.  Rigid, the element's shape does not act; its face is the same triangle.
# Measured on the refined ER30 deck (docs/performance.md, "Session 13 (calculix)"): 5.5 -> 2.9 s of ccx
# CPU per iteration, the preload's first increment identical to the .dat's 7 digits.
RIGID_ELEMENT = "C3D4"
SURFACE_FACE = "S1"  # the C3D4 face (nodes 1 2 3) that is the contact surface


def tet_volumes(xyz: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(m,) signed volumes x 6 of tets (n1 n2 n3 n4) as ccx orders C3D4: positive when n4 lies on the
    side of the right-hand normal of n1 n2 n3 (ccx refuses a tet with a non-positive Jacobian)."""
    a, b, c, d = (xyz[tets[:, k]] for k in range(4))
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)


def surface_tets(tris: np.ndarray, apex: np.ndarray, outward: bool) -> np.ndarray:
    """(m, 4) tets whose face S1 is triangle tris[k] and whose fourth node is apex[k] (indices into one
    array).  outward: the apex lies against the triangle's right-hand normal (a raised shell's face with
    its bottom node below), so the face is written turned (a c b) for a positive volume; else (a b c)."""
    tris = np.asarray(tris)
    face = tris[:, [0, 2, 1]] if outward else tris
    return np.column_stack([face, np.asarray(apex)])

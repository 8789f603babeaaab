"""Elastic-foundation contact between two bones, through cartilage or bone-on-bone.

Each contact is a set of sample points fixed on bone A (cartilage sample points of
a layer, or bone-surface vertices for bony contact), tested against bone B's
signed-distance field.  At a point with bone-to-bone distance d (d > 0 outside B)
and combined cartilage thickness T = t_A + t_B:

    overlap  delta = T - d          (bony contact: T = 0, delta = penetration)
    pressure p(delta)               (cartilage: MaterialCurve at strain delta/T,
                                     plus the bony backstop on delta - T > 0;
                                     bony: Contact.bony_stiffness * delta)
    force on A = area * p * n_B     (n_B = SDF gradient of B; B gets the opposite)
    energy     = area * w(delta),   w = integral of p over the overlap

so the static problem stays a minimisation of potential energy.

Backstop: cartilage cannot be compressed below zero thickness, but the measured
curve ends at a finite strain and its linear extrapolation stays finite at
strain 1, so a large load could push bone through bone.  Past strain 1 (overlap
beyond the combined thickness, i.e. bone touching bone) the contact's
`bony_stiffness` penalty acts on the excess overlap delta - T, with the same
rounded onset as bony contact: pressure and its slope stay continuous (energy
C2), Newton keeps its quadratic convergence, and the excess stays about
p / bony_stiffness + BONY_ONSET / 2 (0.03 mm at 10 MPa for 2000 N/mm^3).  The tangent is
the exact Hessian of that energy: rigid-body terms (both bodies move, the field
moves with B) plus the second derivatives of the distance field itself (for a
trilinear grid, its within-cell mixed derivatives), so Newton converges
quadratically between cell crossings.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


BONY_ONSET = 0.05  # mm over which the bony penalty's stiffness ramps up


@dataclass(frozen=True)
class PiecewiseLinearPressure:
    """p(strain) through (strain, stress) knots, zero below 0, last slope extrapolated.

    Matches MaterialCurve.pressure and adds the analytic integral and slope.
    """

    strain: np.ndarray
    stress: np.ndarray

    @classmethod
    def from_curve(cls, curve) -> "PiecewiseLinearPressure":
        e = np.asarray(curve.strain, float)
        s = np.asarray(curve.stress, float)
        if e[0] > 0.0:  # the curve starts at zero stress at zero strain
            e, s = np.r_[0.0, e], np.r_[0.0, s]
        return cls(e, s)

    def _segments(self, x):
        e, s = self.strain, self.stress
        i = np.clip(np.searchsorted(e, x, side="right") - 1, 0, len(e) - 2)
        slope = (s[i + 1] - s[i]) / (e[i + 1] - e[i])
        return i, slope

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(stress, d stress/d strain, strain energy density = integral of stress) at strain x."""
        x = np.asarray(x, float)
        e, s = self.strain, self.stress
        seg_energy = np.r_[0.0, np.cumsum(0.5 * (s[1:] + s[:-1]) * np.diff(e))]
        xc = np.maximum(x, e[0])
        i, slope = self._segments(xc)
        dx = xc - e[i]
        p = s[i] + slope * dx
        w = seg_energy[i] + s[i] * dx + 0.5 * slope * dx * dx
        on = x > 0.0
        return np.where(on, p, 0.0), np.where(on, slope, 0.0), np.where(on, w, 0.0)


@dataclass
class ContactSide:
    """Sample points on bone A (body-fixed) tested against bone B's distance field.

    `weight` scales the areas: a contact with cartilage on both bones is sampled
    from both sides, each at weight 1/2, so the pair is counted once.
    """

    contact: str
    bone_a: int
    bone_b: int
    local_points: np.ndarray  # (n, 3) in A's body frame
    areas: np.ndarray  # (n,) mm^2, already multiplied by the side weight
    thickness: np.ndarray  # (n,) T = t_A + t_B (0 for bony contact)
    sdf: object  # B's SignedDistanceGrid, in B's body frame
    law: PiecewiseLinearPressure | None  # None: bony penalty
    bony_stiffness: float = 0.0  # N/mm^3
    box_corners: np.ndarray = field(init=False)  # the 8 corners of the points' box (A's frame): bound rigid motion
    law_knots: tuple = field(init=False)  # (strain, stress, energy at each knot) for the compiled kernel

    def __post_init__(self):
        lo, hi = self.local_points.min(0), self.local_points.max(0)
        self.box_corners = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                                     for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        if self.law is None:
            self.law_knots = (np.zeros(2), np.zeros(2), np.zeros(2))
        else:
            e = np.ascontiguousarray(self.law.strain, float)
            st = np.ascontiguousarray(self.law.stress, float)
            self.law_knots = (e, st, np.r_[0.0, np.cumsum(0.5 * (st[1:] + st[:-1]) * np.diff(e))])

    def pressure(self, delta: np.ndarray, T: np.ndarray):
        """(p, dp/d delta, w) for overlaps delta (only called on active points).

        Bony contact: the rounded penalty on delta.  Cartilage: the curve at
        strain delta / T plus the rounded penalty on the excess delta - T (the
        backstop, zero until the layers are squeezed to nothing).
        """
        if self.law is None:
            return rounded_penalty(delta, self.bony_stiffness)
        sig, dsig, W = self.law.evaluate(delta / T)
        p, dp, w = sig, dsig / T, W * T
        if self.bony_stiffness > 0.0:
            bp, bdp, bw = rounded_penalty(delta - T, self.bony_stiffness)
            p, dp, w = p + bp, dp + bdp, w + bw
        return p, dp, w


def rounded_penalty(x: np.ndarray, k: float, d0: float = BONY_ONSET):
    """(p, dp/dx, w) of the penalty k * x with its onset rounded over d0 mm; zero for x <= 0.

    p = k x^2 / (2 d0) below d0, then k (x - d0/2): the pressure slope is
    continuous, so Newton does not chatter between contact states of the few,
    very stiff bone-on-bone points.
    """
    x = np.maximum(np.asarray(x, float), 0.0)
    lo = x < d0
    p = np.where(lo, 0.5 * k * x * x / d0, k * (x - 0.5 * d0))
    dp = np.where(lo, k * x / d0, k)
    w = np.where(lo, k * x**3 / (6.0 * d0), k * (0.5 * x * x - 0.5 * d0 * x + d0 * d0 / 6.0))
    return p, dp, w


def distance_hessian(sdf, q) -> np.ndarray | None:
    """Second derivatives (n, 3, 3) of the field's d at body-frame points q, or None if zero.

    Uses `sdf.hessian(q)` when the field has one; for a trilinear grid (lo,
    spacing, values) the interpolant's mixed derivatives (its pure second
    derivatives vanish inside a cell); other fields count as locally flat.
    """
    if hasattr(sdf, "hessian"):
        return np.asarray(sdf.hessian(q), float)
    if not all(hasattr(sdf, a) for a in ("lo", "spacing", "values")):
        return None
    V = sdf.values
    h = float(sdf.spacing)
    g = (np.asarray(q, float) - sdf.lo) / h
    i = np.floor(g).astype(np.int64)
    n = np.array(V.shape)
    i = np.minimum(i, n - 2)
    ok = np.all((i >= 0) & (g <= n - 1), axis=1)
    out = np.zeros((len(g), 3, 3))
    if not ok.any():
        return out
    iv, f = i[ok], g[ok] - i[ok]
    x0, y0, z0 = iv[:, 0], iv[:, 1], iv[:, 2]
    c = {(a, b, e): V[x0 + a, y0 + b, z0 + e] for a in (0, 1) for b in (0, 1) for e in (0, 1)}
    fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
    dxy = ((c[1, 1, 0] - c[0, 1, 0] - c[1, 0, 0] + c[0, 0, 0]) * (1 - fz)
           + (c[1, 1, 1] - c[0, 1, 1] - c[1, 0, 1] + c[0, 0, 1]) * fz) / h**2
    dxz = ((c[1, 0, 1] - c[0, 0, 1] - c[1, 0, 0] + c[0, 0, 0]) * (1 - fy)
           + (c[1, 1, 1] - c[0, 1, 1] - c[1, 1, 0] + c[0, 1, 0]) * fy) / h**2
    dyz = ((c[0, 1, 1] - c[0, 0, 1] - c[0, 1, 0] + c[0, 0, 0]) * (1 - fx)
           + (c[1, 1, 1] - c[1, 0, 1] - c[1, 1, 0] + c[1, 0, 0]) * fx) / h**2
    Hk = np.zeros((len(iv), 3, 3))
    Hk[:, 0, 1] = Hk[:, 1, 0] = dxy
    Hk[:, 0, 2] = Hk[:, 2, 0] = dxz
    Hk[:, 1, 2] = Hk[:, 2, 1] = dyz
    out[ok] = Hk
    return out


def contact_side_terms(n, r_a, r_b, area, p, dp, hess_world=None, tangent=True):
    """Summed generalized forces (12,) and Hessian (12, 12) of one side's active points.

    DOF order: A (tx ty tz rx ry rz), then B.  n: grad d at the points (world),
    r_a = x - origin_A, r_b = x - origin_B, area-weighted pressure p and its slope
    dp (per mm of overlap), hess_world (N, 3, 3) the field's second derivatives in
    world axes (None = flat).  Everything is reduced with matrix products, so the
    cost is linear in the number of points with a small constant.
    """
    from anklelang.physics.kinematics import skew

    m = len(n)
    J = np.empty((m, 12))
    J[:, 0:3] = n
    J[:, 3:6] = np.cross(r_a, n)
    J[:, 6:9] = -n
    J[:, 9:12] = -np.cross(r_b, n)
    ap = area * p
    Q = J.T @ ap  # generalized force = -dE/dq = a p dd/dq
    if not tangent:
        return Q, None
    H = (J * (area * dp)[:, None]).T @ J
    # -sum a p * (second derivative of d under the rigid motions of A and B)
    eye = np.eye(3)
    apn = n * ap[:, None]
    S_a, S_b = apn.T @ r_a, apn.T @ r_b  # sum a p n r^T
    s_a, s_b = np.trace(S_a), np.trace(S_b)
    G_a = 0.5 * (S_a + S_a.T) - s_a * eye
    G_b = 0.5 * (S_b + S_b.T) - s_b * eye
    N = skew(apn.sum(0))
    C = -S_a + s_a * eye  # omega_A x omega_B block
    D2 = np.zeros((12, 12))
    D2[3:6, 3:6] = G_a
    D2[9:12, 9:12] = G_b
    D2[6:9, 9:12], D2[9:12, 6:9] = N, N.T
    D2[0:3, 9:12], D2[9:12, 0:3] = -N, -N.T
    D2[3:6, 9:12], D2[9:12, 3:6] = C, C.T
    if hess_world is not None:  # curvature of the field: J_rel^T Hd J_rel, x_rel = x_A - x_B
        Jr = np.zeros((m, 3, 12))
        Jr[:, :, 0:3] = eye
        Jr[:, :, 3:6] = -skew(r_a)
        Jr[:, :, 6:9] = -eye
        Jr[:, :, 9:12] = skew(r_b)
        A = np.matmul(hess_world * ap[:, None, None], Jr)
        D2 += Jr.reshape(-1, 12).T @ A.reshape(-1, 12)
    return Q, H - D2


def cluster_samples(points, areas, thickness, resolution):
    """Merge sample points into cells of `resolution` mm: area-weighted centre and thickness, summed area.

    The elastic foundation only needs the overlap field resolved at the scale
    over which it varies; far finer sampling (the compiler's) costs time only.
    """
    if resolution is None or resolution <= 0 or len(points) == 0:
        return points, areas, thickness
    keys = np.floor(points / resolution).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.ravel()
    k = inv.max() + 1
    A = np.bincount(inv, weights=areas, minlength=k)
    P = np.column_stack([np.bincount(inv, weights=areas * points[:, j], minlength=k) for j in range(3)])
    T = np.bincount(inv, weights=areas * thickness, minlength=k)
    return P / A[:, None], A, T / A

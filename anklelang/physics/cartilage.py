"""Elastic-foundation contact between two bones, through cartilage or bone-on-bone.

Each contact is a set of sample points fixed on bone A (cartilage sample points of
a layer, or bone-surface vertices for bony contact), tested against bone B's
signed-distance field.  At a point with bone-to-bone distance d (d > 0 outside B)
and combined cartilage thickness T = t_A + t_B:

    overlap  delta = T - d          (bony contact: T = 0, delta = penetration)
    pressure p(delta)               (cartilage: MaterialCurve at strain delta/T;
                                     bony: Contact.bony_stiffness * delta)
    force on A = area * p * n_B     (n_B = SDF gradient of B; B gets the opposite)
    energy     = area * w(delta),   w = integral of p over the overlap

so the static problem stays a minimisation of potential energy.  The tangent is
exact for the rigid-body terms (both bodies move, the SDF moves with B); the
curvature of B's surface is neglected (its second-order term is p/radius, small
against the layer stiffness p'/T).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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

    def pressure(self, delta: np.ndarray, T: np.ndarray):
        """(p, dp/d delta, w) for overlaps delta (only called on active points)."""
        if self.law is None:
            k = self.bony_stiffness
            return k * delta, np.full_like(delta, k), 0.5 * k * delta * delta
        sig, dsig, W = self.law.evaluate(delta / T)
        return sig, dsig / T, W * T


def contact_point_terms(x, n, r_a, r_b, area, p, dp):
    """Generalized forces (n, 12) and Hessian blocks (n, 12, 12) of one side's active points.

    DOF order per point: A (tx ty tz rx ry rz), then B.  x world points on A,
    n unit outward normals of B at x (world), r_a = x - origin_A, r_b = x - origin_B,
    area-weighted pressure p and its slope dp (per mm of overlap).
    """
    from anklelang.physics.kinematics import skew

    m = len(x)
    j = np.empty((m, 12))
    j[:, 0:3] = n
    j[:, 3:6] = np.cross(r_a, n)
    j[:, 6:9] = -n
    j[:, 9:12] = -np.cross(r_b, n)
    ap = area * p
    Q = ap[:, None] * j  # generalized force = -dE/dq = a p dd/dq
    H = (area * dp)[:, None, None] * j[:, :, None] * j[:, None, :]
    # -a p * (second derivative of d under the rigid motions of A and B)
    eye = np.eye(3)
    nra = np.einsum("ij,ij->i", n, r_a)[:, None, None]
    nrb = np.einsum("ij,ij->i", n, r_b)[:, None, None]
    G_a = 0.5 * (n[:, :, None] * r_a[:, None, :] + r_a[:, :, None] * n[:, None, :]) - nra * eye
    G_b = 0.5 * (n[:, :, None] * r_b[:, None, :] + r_b[:, :, None] * n[:, None, :]) - nrb * eye
    N = skew(n)
    C = -n[:, :, None] * r_a[:, None, :] + nra * eye  # omega_A x omega_B block
    D2 = np.zeros((m, 12, 12))
    D2[:, 3:6, 3:6] = G_a
    D2[:, 9:12, 9:12] = G_b
    D2[:, 6:9, 9:12] = N
    D2[:, 9:12, 6:9] = np.swapaxes(N, 1, 2)
    D2[:, 0:3, 9:12] = -N
    D2[:, 9:12, 0:3] = -np.swapaxes(N, 1, 2)
    D2[:, 3:6, 9:12] = C
    D2[:, 9:12, 3:6] = np.swapaxes(C, 1, 2)
    H -= ap[:, None, None] * D2
    return Q, H

"""Mohr-Coulomb point plasticity for three-dimensional states: the return map and its tangent.

The counterpart of `return_map` for (N, 6) states [xx, yy, zz, xy, yz, xz] (tensor shear,
tension positive; the first four entries mean what the 2-D 4-vector's do, so a plane state
embeds as [xx, yy, zz, xy, 0, 0]). The material, the result type and the region codes are
the 2-D module's, and so is the return in sorted principal space (plane, edges, apex,
tension cut-off): only the way to principal space differs. There the in-plane Mohr circle
and zz give the principal values in closed form; here a symmetric eigen-decomposition does,
and the tangent gains a spin term for each of the three eigenframe shear pairs. See
docs/method.md, "The three-dimensional return".
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from hopper_fenicsx.materials.elastic import elastic_compliance, elastic_stiffness
from hopper_fenicsx.materials.kinematics import as_states, tensors_3d
from hopper_fenicsx.materials.return_map import (
    _SPIN_GAP,
    ELASTIC,
    MohrCoulomb,
    ReturnResult,
    _clip_at_cutoff,
    _constants,
    _return_principal,
)

__all__ = [
    "principal_stresses_3d",
    "yield_function_3d",
    "return_map_3d",
    "consistent_tangent_3d",
    "update_stress_3d",
]

# Voigt weights of the tensor-shear 6-vector in a double contraction.
_W6 = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])

# The eigenframe shear pairs (a, b), a < b in sorted principal order; pair k is the
# tangent's basis row 3 + k.
_PAIRS = ((0, 1), (1, 2), (0, 2))

# _constants(mat).jac[region, case] is the principal Jacobian in the 2-D module's
# (p, q, z) order; in its case 2 (z the minor) that order is the sorted one.
_SORTED_CASE = 2

# The closed-form eigenvalues that screen out elastic points lose up to ~sqrt(eps) of
# the stress scale where two of them nearly coincide; a point is passed on to the
# exact decomposition unless it is elastic by this relative margin.
_SCREEN_MARGIN = 1e-6


@lru_cache(maxsize=64)
def _elastic_6(mat: MohrCoulomb) -> tuple[np.ndarray, np.ndarray]:
    return elastic_stiffness(mat.E, mat.nu, 6), elastic_compliance(mat.E, mat.nu, 6)


def _sym_outer(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(..., 6) state of sym(u v^T) for (..., 3) vectors u, v."""
    out = np.empty(u.shape[:-1] + (6,))
    out[..., :3] = u * v
    out[..., 3] = 0.5 * (u[..., 0] * v[..., 1] + u[..., 1] * v[..., 0])
    out[..., 4] = 0.5 * (u[..., 1] * v[..., 2] + u[..., 2] * v[..., 1])
    out[..., 5] = 0.5 * (u[..., 0] * v[..., 2] + u[..., 2] * v[..., 0])
    return out


def _screen(trial: np.ndarray, k) -> np.ndarray:
    """Indices of the points that may be outside the elastic domain.

    Trigonometric closed form of the extreme principal values (no LAPACK call per
    point), biased towards "maybe active" by _SCREEN_MARGIN; the exact decision is
    taken on the candidates only, with their eigen-decomposition.
    """
    q = (trial[:, 0] + trial[:, 1] + trial[:, 2]) / 3.0
    a, b, c = trial[:, 0] - q, trial[:, 1] - q, trial[:, 2] - q
    d, e, g = trial[:, 3], trial[:, 4], trial[:, 5]  # xy, yz, xz
    p = np.sqrt((a * a + b * b + c * c + 2.0 * (d * d + e * e + g * g)) / 6.0)
    det = a * (b * c - e * e) - d * (d * c - e * g) + g * (d * e - b * g)
    p3 = 2.0 * p * p * p
    r = np.divide(det, p3, out=np.zeros_like(det), where=p3 > 0.0)
    theta = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    s1 = q + 2.0 * p * np.cos(theta)
    s3 = q + 2.0 * p * np.cos(theta + 2.0 * np.pi / 3.0)
    f = (s1 - s3) + (s1 + s3) * k.sphi - k.kc
    slack = _SCREEN_MARGIN * (np.abs(q) + p)
    active = f > -slack
    if k.cutoff is not None:
        active |= s1 > k.cutoff - slack
    return np.flatnonzero(active)


class _Solution3(NamedTuple):
    """The return on its non-elastic points, with what the tangent needs."""

    idx: np.ndarray  # (M,) indices of the non-elastic points
    trial: np.ndarray  # (M, 6) their trial states
    principal: np.ndarray  # (M, 3) sorted trial principal stresses s1 >= s2 >= s3
    returned: np.ndarray  # (M, 3) returned principal stresses, same order
    frame: np.ndarray  # (M, 3, 3) trial eigenvectors, column i for principal i
    region: np.ndarray  # (M,) int8 region, TENSION_CUTOFF included
    base_region: np.ndarray  # (M,) int8 Mohr-Coulomb region before any cut-off
    clipped: np.ndarray | None  # (M, 3) bool, sorted order, or None


def _solve(trial: np.ndarray, mat: MohrCoulomb) -> _Solution3:
    """Return map on (N, 6) trial states, on the points that are not elastic."""
    k = _constants(mat)
    idx = _screen(trial, k)
    sub = trial[idx]
    w, V = np.linalg.eigh(tensors_3d(sub))
    # eigh sorts ascending; the return wants s1 >= s2 >= s3.
    S1, S2, S3 = w[:, 2], w[:, 1], w[:, 0]
    F = S1 - S3
    F += (S1 + S3) * k.sphi
    F -= k.kc
    active = F > 0.0
    if k.cutoff is not None:
        active |= S1 > k.cutoff
    keep = np.flatnonzero(active)
    idx, sub, V, F = idx[keep], sub[keep], V[keep, :, ::-1], F[keep]
    S1, S2, S3 = S1[keep], S2[keep], S3[keep]
    r1, r2, r3, reg = _return_principal(S1, S2, S3, F, k)
    clipped, base_region = _clip_at_cutoff((r1, r2, r3), reg, k)
    return _Solution3(idx, sub, np.stack([S1, S2, S3], axis=1), np.stack([r1, r2, r3], axis=1),
                      V, reg, base_region, clipped)


def principal_stresses_3d(stress) -> np.ndarray:
    """(N, 3) principal stresses sorted s1 >= s2 >= s3 of (N, 6) states."""
    s = as_states(stress, components=6)
    return np.linalg.eigvalsh(tensors_3d(s))[:, ::-1]


def yield_function_3d(stress, material: MohrCoulomb) -> np.ndarray:
    """(N,) Mohr-Coulomb yield function f (Pa) of (N, 6) states; admissible where f <= 0."""
    k = _constants(material)
    ps = principal_stresses_3d(stress)
    return (ps[:, 0] - ps[:, 2]) + (ps[:, 0] + ps[:, 2]) * k.sphi - k.kc


def return_map_3d(trial_stress, material: MohrCoulomb) -> ReturnResult:
    """Return (N, 6) trial stresses to the Mohr-Coulomb yield surface.

    As :func:`return_map.return_map`, with (N, 6) stress and plastic strain: the
    principal return is applied in the trial eigenframe, which it leaves unchanged.
    """
    trial = as_states(trial_stress, "trial_stress", components=6)
    n = trial.shape[0]
    stress = trial.copy()
    region = np.zeros(n, dtype=np.int8)
    plastic = np.zeros_like(trial)
    eq = np.zeros(n)
    sol = _solve(trial, material)
    if sol.idx.size:
        # sigma = sum_i r_i n_i n_i^T, the n_i the trial eigenvectors.
        projectors = _sym_outer(sol.frame.transpose(0, 2, 1), sol.frame.transpose(0, 2, 1))
        out = np.einsum("mi,mik->mk", sol.returned, projectors)
        stress[sol.idx] = out
        region[sol.idx] = sol.region
        ep = (sol.trial - out) @ _elastic_6(material)[1].T
        plastic[sol.idx] = ep
        eq[sol.idx] = np.sqrt((2.0 / 3.0) * (ep * ep) @ _W6)
    return ReturnResult(stress, region != ELASTIC, plastic, eq, region)


def consistent_tangent_3d(trial_stress, material: MohrCoulomb) -> np.ndarray:
    """(N, 6, 6) consistent tangent d(stress)/d(strain increment).

    ``C = dR/d(trial) @ D``: with E_i = n_i n_i^T the trial eigenprojectors and
    G_ab = sym(n_a n_b^T), ``dR = sum_ij J_ij E_i (x) E_j + sum_{a<b} 2 (sig_a - sig_b) /
    (s_a - s_b) G_ab (x) G_ab``, J the 2-D module's principal Jacobian of the region.
    Where s_a and s_b coincide (relative gap below _SPIN_GAP) the spin ratio takes its
    limit J_aa - J_ab.  Acts like D: ``d_stress = d_strain @ C[n].T``.
    """
    trial = as_states(trial_stress, "trial_stress", components=6)
    k = _constants(material)
    D = _elastic_6(material)[0]
    tangent = np.broadcast_to(D, (trial.shape[0], 6, 6)).copy()
    sol = _solve(trial, material)
    M = sol.idx.size
    if M == 0:
        return tangent
    J = np.zeros((M, 6, 6))
    J[:, :3, :3] = k.jac[sol.base_region, _SORTED_CASE]
    if sol.clipped is not None:
        J[:, :3, :3][sol.clipped] = 0.0
    s, r = sol.principal, sol.returned
    scale = np.maximum(np.abs(s[:, 0]), np.abs(s[:, 2]))
    rows = np.arange(M)
    n = sol.frame.transpose(0, 2, 1)  # n[:, i] is eigenvector i
    basis = np.empty((M, 6, 6))
    basis[:, :3] = _sym_outer(n, n)
    for slot, (a, b) in enumerate(_PAIRS):
        gap = s[:, a] - s[:, b]
        # Same test as the 2-D code's, which compares the Mohr radius (half the gap).
        near = 0.5 * gap <= _SPIN_GAP * scale
        ratio = (r[:, a] - r[:, b]) / np.where(near, 1.0, gap)
        ratio[near] = J[rows[near], a, a] - J[rows[near], a, b]
        J[:, 3 + slot, 3 + slot] = 2.0 * ratio
        basis[:, 3 + slot] = _sym_outer(n[:, a], n[:, b])
    # dR/dtrial = B^T J (B W): the W-weighted contraction picks the eigenframe
    # components of the trial increment.
    dR = np.matmul(basis.transpose(0, 2, 1), np.matmul(J, basis * _W6))
    tangent[sol.idx] = (dR.reshape(-1, 6) @ D).reshape(M, 6, 6)
    return tangent


def update_stress_3d(stress_old, strain_increment, material: MohrCoulomb) -> ReturnResult:
    """Elastic predictor ``stress_old + d_strain @ D.T`` then :func:`return_map_3d`."""
    stress_old = as_states(stress_old, "stress_old", components=6)
    de = as_states(strain_increment, "strain_increment", components=6)
    D = _elastic_6(material)[0]
    return return_map_3d(stress_old + de @ D.T, material)

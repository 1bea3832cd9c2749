"""Mohr-Coulomb point plasticity in vectorised NumPy: the return map and its tangent.

Nothing here knows about meshes or dolfinx: arrays of point values in, arrays out, so the
same code serves quadrature points, tests and benchmarks. States are (N, 4) arrays
[xx, yy, zz, xy] with tensor shear, tension positive; principal stresses sorted s1 >= s2 >= s3;
angles in degrees. The return is the implicit closest-point projection in the energy norm of
the elastic stiffness, in principal space: elastic, main plane, the two edges and the apex,
each in closed form (de Souza Neto, Peric and Owen 2008, ch. 8), and an optional tension
cut-off that clips. The conventions, the region selection and the apex's plastic strain are
set out in docs/method.md, "The Mohr-Coulomb return map".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.materials.elastic import (
    check_elastic,
    elastic_compliance,
    elastic_stiffness,
    lame_parameters,
    material_number,
)
from hopper_fenicsx.materials.kinematics import as_states as _as_states

__all__ = [
    "ELASTIC",
    "PLANE",
    "EDGE_COMPRESSION",
    "EDGE_EXTENSION",
    "APEX",
    "TENSION_CUTOFF",
    "MohrCoulomb",
    "ReturnResult",
    "principal_stresses",
    "yield_function",
    "return_map",
    "consistent_tangent",
    "update_stress",
]

#: Region codes returned in :attr:`ReturnResult.region`.
ELASTIC = 0
PLANE = 1
EDGE_COMPRESSION = 2  # s1 = s2 > s3
EDGE_EXTENSION = 3  # s1 > s2 = s3
APEX = 4
TENSION_CUTOFF = 5  # only with MohrCoulomb.tension_cutoff set

# Voigt weights of the tensor-shear 4-vector in a double contraction.
_W = np.array([1.0, 1.0, 1.0, 2.0])
MIN_FRICTION_ANGLE = 1e-6  # degrees (c cot(phi) at c = 1e14 Pa: 6e21 Pa)

# Relative gap below which two in-plane principal stresses are treated as
# equal when the tangent's spin term is formed (it then uses its limit).
_SPIN_GAP = 1e-10


@dataclass(frozen=True)
class MohrCoulomb:
    """Perfectly plastic, non-associated Mohr-Coulomb material.

    E : Young's modulus (Pa), > 0.
    nu : Poisson's ratio, -1 < nu < 0.5.
    phi : friction angle (degrees), 0 <= phi < 90.  ``phi = 0`` is Tresca.
    psi : dilatancy angle (degrees), 0 <= psi <= phi.
    c : cohesion (Pa), >= 0.
    tension_cutoff : optional largest admissible principal stress (Pa);
        0 <= tension_cutoff <= c cot(phi).  See the module docstring: it is a
        simple clip, not a closest-point return.
    """

    E: float
    nu: float
    phi: float
    psi: float = 0.0
    c: float = 0.0
    tension_cutoff: float | None = None

    def __post_init__(self):
        def number(name):
            value = material_number(name, getattr(self, name))
            object.__setattr__(self, name, value)
            return value

        E, nu = check_elastic(self.E, self.nu)  # the elastic part's own ranges
        object.__setattr__(self, "E", E)
        object.__setattr__(self, "nu", nu)
        phi, psi, c = (number(n) for n in ("phi", "psi", "c"))
        if not 0.0 <= phi < 90.0:
            raise SceneError("material.phi",
                             f"friction angle must be in [0, 90) degrees, got {phi}")
        if 0.0 < phi < MIN_FRICTION_ANGLE:  # sin(radians()) of a subnormal angle is 0
            raise SceneError("material.phi", f"friction angle must be 0 or >= "
                             f"{MIN_FRICTION_ANGLE:g} degrees (the apex c cot(phi) stays "
                             f"finite), got {phi}")
        if not 0.0 <= psi <= phi:
            raise SceneError(
                "material.psi",
                f"dilatancy angle must be in [0, phi] = [0, {phi}] degrees, got {psi}"
            )
        if not c >= 0:
            raise SceneError("material.c", f"cohesion must be >= 0 Pa, got {c}")
        if self.tension_cutoff is not None:
            t = number("tension_cutoff")
            if t < 0:
                raise SceneError("material.tension_cutoff", f"must be >= 0 Pa, got {t}")
            apex = self.apex_stress
            if apex is not None and t > apex * (1 + 1e-12):
                # Above the apex the cut-off could never act; reject it rather
                # than silently ignore a value the user believes matters.
                raise SceneError(
                    "material.tension_cutoff",
                    f"must not exceed the Mohr-Coulomb apex c cot(phi) = {apex} Pa, got {t}",
                )

    @property
    def shear_modulus(self) -> float:
        """G = mu_Lame = E / (2 (1 + nu))."""
        return lame_parameters(self.E, self.nu)[1]

    @property
    def lame_mu(self) -> float:
        return self.shear_modulus

    @property
    def lame_lambda(self) -> float:
        """lambda = E nu / ((1 + nu)(1 - 2 nu))."""
        return lame_parameters(self.E, self.nu)[0]

    @property
    def bulk_modulus(self) -> float:
        """K = E / (3 (1 - 2 nu))."""
        return self.E / (3.0 * (1.0 - 2.0 * self.nu))

    @property
    def apex_stress(self) -> float | None:
        """Hydrostatic stress of the apex, c cot(phi); None for phi = 0."""
        if self.phi == 0.0:
            return None
        phi = math.radians(self.phi)
        return self.c * math.cos(phi) / math.sin(phi)


class ReturnResult(NamedTuple):
    """Outcome of a return map at N points.

    stress : (N, 4) returned stress ((N, 6), and so the plastic strain, from
        return_map_3d).
    yielded : (N,) bool, True where the trial stress was not admissible.
    plastic_strain : (N, 4) plastic strain increment ``D^-1 (trial - stress)``
        (tensor shear).
    equivalent_plastic_strain : (N,) increment ``sqrt(2/3 e:e)`` of the full
        3-D plastic strain increment tensor e (volumetric part included, so a
        dilatant flow counts its dilation too).
    region : (N,) int8, one of ELASTIC, PLANE, EDGE_COMPRESSION,
        EDGE_EXTENSION, APEX, TENSION_CUTOFF.
    """

    stress: np.ndarray
    yielded: np.ndarray
    plastic_strain: np.ndarray
    equivalent_plastic_strain: np.ndarray
    region: np.ndarray


def principal_stresses(stress) -> np.ndarray:
    """(N, 3) principal stresses sorted s1 >= s2 >= s3 (zz included)."""
    s = _as_states(stress)
    m = 0.5 * (s[:, 0] + s[:, 1])
    dx = 0.5 * (s[:, 0] - s[:, 1])
    r = np.sqrt(dx * dx + s[:, 3] * s[:, 3])
    p, q, z = m + r, m - r, s[:, 2]
    out = np.empty((s.shape[0], 3))
    np.maximum(p, z, out=out[:, 0])
    np.maximum(q, np.minimum(p, z), out=out[:, 1])
    np.minimum(q, z, out=out[:, 2])
    return out


def yield_function(stress, material: MohrCoulomb) -> np.ndarray:
    """(N,) Mohr-Coulomb yield function f (Pa); admissible where f <= 0."""
    k = _constants(material)
    ps = principal_stresses(stress)
    return (ps[:, 0] - ps[:, 2]) + (ps[:, 0] + ps[:, 2]) * k.sphi - k.kc


class _Constants(NamedTuple):
    sphi: float
    spsi: float
    kc: float  # 2 c cos(phi)
    lam: float
    two_g: float
    inv_a: float  # 1 / (a . D b), main plane
    db: tuple  # D b, main plane, in sorted principal order
    inv_ab_c: float  # 1 / (A + B), edge s1 = s2
    inv_ab_e: float  # 1 / (A + B'), edge s2 = s3
    apex: float | None
    cutoff: float | None
    D: np.ndarray
    C: np.ndarray
    jac: np.ndarray  # (5, 3, 3, 3): region, case, then J in (p, q, z) order


# For each case (where zz sits among the in-plane eigenvalues p >= q), the
# (p, q, z) index of sorted principal k.  Case 0: z >= p; 1: q <= z < p;
# 2: z < q.
_SORTED_FROM_PQZ = ((2, 0, 1), (0, 2, 1), (0, 1, 2))


@lru_cache(maxsize=64)
def _constants(mat: MohrCoulomb) -> _Constants:
    sphi = math.sin(math.radians(mat.phi))
    spsi = math.sin(math.radians(mat.psi))
    kc = 2.0 * mat.c * math.cos(math.radians(mat.phi))
    lam, G = mat.lame_lambda, mat.shear_modulus
    two_g = 2.0 * G

    def d_principal(v):
        v = np.asarray(v, dtype=float)
        return lam * v.sum() + two_g * v

    # Gradients of the three planes met in the sextant s1 >= s2 >= s3 and its
    # neighbours: main (s1, s3), "compression" neighbour (s2, s3) and
    # "extension" neighbour (s1, s2); a for f, b for g.
    a_main = np.array([1 + sphi, 0.0, -(1 - sphi)])
    b_main = np.array([1 + spsi, 0.0, -(1 - spsi)])
    a_c, b_c = a_main[[1, 0, 2]], b_main[[1, 0, 2]]
    a_e, b_e = a_main[[0, 2, 1]], b_main[[0, 2, 1]]
    A = a_main @ d_principal(b_main)  # = 4 lam sphi spsi + 4 G (1 + sphi spsi) > 0
    Bc = a_main @ d_principal(b_c)
    Be = a_main @ d_principal(b_e)
    # Never zero, so no guard is needed (Tresca and phi -> 90 included):
    # A + Bc = 8 K sphi spsi + 2 G (3 - sphi - spsi + sphi spsi / 3) > 0,
    # A + Be = 8 K sphi spsi + 2 G (3 + sphi + spsi + sphi spsi / 3) > 0.
    db = d_principal(b_main)

    eye = np.eye(3)
    j_plane = eye - np.outer(db, a_main) / A
    # On an edge the two multipliers enter the stress only through their sum,
    # whose driving force is f_main + f_neighbour.
    j_edge_c = eye - np.outer(d_principal(b_main + b_c), a_main + a_c) / (2 * (A + Bc))
    j_edge_e = eye - np.outer(d_principal(b_main + b_e), a_main + a_e) / (2 * (A + Be))
    # The two rows of the equal pair agree analytically; average them so the
    # equality is exact in floating point, as it is in the returned stress.
    j_edge_c[[0, 1]] = 0.5 * (j_edge_c[0] + j_edge_c[1])
    j_edge_e[[1, 2]] = 0.5 * (j_edge_e[1] + j_edge_e[2])
    sorted_jac = [eye, j_plane, j_edge_c, j_edge_e, np.zeros((3, 3))]
    jac = np.zeros((5, 3, 3, 3))
    for region, js in enumerate(sorted_jac):
        for case, perm in enumerate(_SORTED_FROM_PQZ):
            jac[region, case][np.ix_(perm, perm)] = js

    return _Constants(
        sphi=sphi,
        spsi=spsi,
        kc=kc,
        lam=lam,
        two_g=two_g,
        inv_a=1.0 / A,
        db=tuple(float(x) for x in db),
        inv_ab_c=1.0 / (A + Bc),
        inv_ab_e=1.0 / (A + Be),
        apex=mat.apex_stress,
        cutoff=mat.tension_cutoff,
        D=elastic_stiffness(mat.E, mat.nu),
        C=elastic_compliance(mat.E, mat.nu),
        jac=jac,
    )


def _return_sorted(s1, s2, s3, f, k: _Constants):
    """Return sorted trial principal stresses with f > 0 to the yield surface.

    Returns (r1, r2, r3, region); the r arrays are new and sorted.
    """
    db1, db2, db3 = k.db
    dg = f * k.inv_a
    r1 = s1 - dg * db1
    r2 = s2 - dg * db2
    r3 = s3 - dg * db3
    region = np.full(s1.shape, PLANE, dtype=np.int8)

    bad = np.flatnonzero((r1 < r2) | (r2 < r3))
    if bad.size == 0:
        return r1, r2, r3, region

    t1, t2, t3, ft = s1[bad], s2[bad], s3[bad], f[bad]
    sphi, spsi, lam, two_g, kc = k.sphi, k.spsi, k.lam, k.two_g, k.kc
    to_comp = (1 - spsi) * (t1 - t2) <= (1 + spsi) * (t2 - t3)

    # Edge s1 = s2: sum of multipliers g = (f_main + f_23) / (A + B); the
    # plastic strain is (g (1 + spsi) split over 1, 2 ; -g (1 - spsi)), so
    # the stress moves by lam 2 spsi g plus 2G times that strain.
    f23 = (t2 - t3) + (t2 + t3) * sphi - kc
    g = (ft + f23) * k.inv_ab_c
    shift = 2.0 * lam * spsi * g
    u12 = 0.5 * (t1 + t2) - shift - 0.5 * two_g * (1 + spsi) * g
    u3c = t3 - shift + two_g * (1 - spsi) * g

    # Edge s2 = s3: neighbour plane (s1, s2).
    f12 = (t1 - t2) + (t1 + t2) * sphi - kc
    g = (ft + f12) * k.inv_ab_e
    shift = 2.0 * lam * spsi * g
    u1e = t1 - shift - two_g * (1 + spsi) * g
    u23 = 0.5 * (t2 + t3) - shift + 0.5 * two_g * (1 - spsi) * g

    e1 = np.where(to_comp, u12, u1e)
    e2 = np.where(to_comp, u12, u23)
    e3 = np.where(to_comp, u3c, u23)
    reg = np.where(to_comp, EDGE_COMPRESSION, EDGE_EXTENSION).astype(np.int8)
    if k.apex is not None:
        beyond = (e1 < e2) | (e2 < e3)
        e1[beyond] = e2[beyond] = e3[beyond] = k.apex
        reg[beyond] = APEX
    r1[bad], r2[bad], r3[bad], region[bad] = e1, e2, e3, reg
    return r1, r2, r3, region


def _return_principal(S1, S2, S3, F, k: _Constants):
    """Sorted return of the active points (f > 0 or, with a cut-off, s1 above it).

    Points with f <= 0 (active through the cut-off only) are kept and marked
    ELASTIC, for :func:`_clip_at_cutoff` to clip.  Returns (r1, r2, r3, region),
    new arrays.  Shared with the three-dimensional return (return_map_3d).
    """
    if k.cutoff is None:
        return _return_sorted(S1, S2, S3, F, k)
    r1, r2, r3 = S1.copy(), S2.copy(), S3.copy()
    reg = np.zeros(S1.size, dtype=np.int8)
    mc = np.flatnonzero(F > 0.0)
    r1[mc], r2[mc], r3[mc], reg[mc] = _return_sorted(S1[mc], S2[mc], S3[mc], F[mc], k)
    return r1, r2, r3, reg


def _clip_at_cutoff(values, reg, k: _Constants):
    """Clip the three principal-stress arrays `values` at the tension cut-off, in place.

    Marks TENSION_CUTOFF in `reg` where any was clipped.  Returns (clipped, region
    before the clip): clipped is (M, 3) bool in the order of `values` (the tangent
    zeroes those rows), or None without a cut-off.
    """
    if k.cutoff is None:
        return None, reg
    base_region = reg.copy()
    clipped = np.stack([v > k.cutoff for v in values], axis=1)
    for v in values:
        np.minimum(v, k.cutoff, out=v)
    reg[clipped.any(axis=1)] = TENSION_CUTOFF
    return clipped, base_region


class _Solution(NamedTuple):
    """What the tangent needs besides the stress (on the non-elastic subset)."""

    idx: np.ndarray  # indices of the non-elastic points
    region: np.ndarray  # (M,) int8 Mohr-Coulomb region, before any cut-off
    case: np.ndarray  # (M,) int8, see _SORTED_FROM_PQZ
    clipped: np.ndarray | None  # (M, 3) bool in (p, q, z) order, or None
    gap_ratio: np.ndarray  # (M,) (sig_p - sig_q) / (p - q), or nan at p ~ q
    c2: np.ndarray
    s2: np.ndarray


def _in_plane_radius(sxx, syy, sxy):
    """Mean and radius of the in-plane Mohr circle: p, q = m +- r."""
    m = 0.5 * (sxx + syy)
    dx = 0.5 * (sxx - syy)
    # sqrt of squares rather than hypot: 6x faster, and stresses in Pa are
    # nowhere near the 1e154 where the squares would overflow.
    r = np.sqrt(dx * dx + sxy * sxy)
    return m, r


def _solve(trial: np.ndarray, mat: MohrCoulomb):
    """Return map on the (N, 4) trial states.

    Returns (stress, region, idx, trial_sub, details): idx are the
    non-elastic points, trial_sub = trial[idx], and details() builds what
    the tangent needs on that subset (None when every point is elastic).
    """
    k = _constants(mat)
    szz = trial[:, 2]
    m, r = _in_plane_radius(trial[:, 0], trial[:, 1], trial[:, 3])
    p = m + r
    q = np.subtract(m, r, out=m)
    s1 = np.maximum(p, szz)
    s3 = np.minimum(q, szz)
    f = s1 - s3
    f += (s1 + s3) * k.sphi
    f -= k.kc
    active = f > 0.0
    if k.cutoff is not None:
        active |= s1 > k.cutoff
    idx = np.flatnonzero(active)

    stress = trial.copy()
    region = np.zeros(trial.shape[0], dtype=np.int8)
    if idx.size == 0:
        return stress, region, idx, trial[idx], None

    # One gather of the active rows; recomputing the principal values there
    # is cheaper than gathering each intermediate array.
    sub = trial[idx]
    sxx, syy, Z, sxy = sub[:, 0], sub[:, 1], sub[:, 2], sub[:, 3]
    M, R = _in_plane_radius(sxx, syy, sxy)
    P = M + R
    Q = M - R
    S1 = np.maximum(P, Z)
    S3 = np.minimum(Q, Z)
    S2 = np.maximum(Q, np.minimum(P, Z))
    F = f[idx]
    hi = Z >= P
    lo = Z < Q
    r1, r2, r3, reg = _return_principal(S1, S2, S3, F, k)
    # Back from sorted to (p, q, z) order; ties are harmless because the
    # return gives equal values for equal trial values.
    sp = np.where(hi, r2, r1)
    sq = np.where(lo, r2, r3)
    sz = np.where(hi, r1, np.where(lo, r3, r2))
    clipped, base_region = _clip_at_cutoff((sp, sq, sz), reg, k)

    # Rebuild the in-plane block with the trial eigenvectors:
    # sigma = m I + r [[cos 2t, sin 2t], [sin 2t, -cos 2t]], where
    # (cos 2t, sin 2t) = ((sxx - syy)/2, sxy) / r; for r = 0 any t will do.
    zero = R == 0.0
    inv_r = 1.0 / np.where(zero, 1.0, R)
    inv_r[zero] = 0.0
    c2 = (sxx - syy) * (0.5 * inv_r)
    c2[zero] = 1.0
    s2 = sxy * inv_r
    ms = 0.5 * (sp + sq)
    rs = 0.5 * (sp - sq)
    out = np.empty_like(sub)
    rc = rs * c2
    np.add(ms, rc, out=out[:, 0])
    np.subtract(ms, rc, out=out[:, 1])
    out[:, 2] = sz
    np.multiply(rs, s2, out=out[:, 3])
    stress[idx] = out
    region[idx] = reg

    def details():
        case = np.where(hi, 0, np.where(lo, 2, 1)).astype(np.int8)
        scale = np.maximum(np.abs(S1), np.abs(S3))
        ratio = rs * inv_r
        ratio[R <= _SPIN_GAP * scale] = np.nan
        return _Solution(idx, base_region, case, clipped, ratio, c2, s2)

    return stress, region, idx, sub, details


def return_map(trial_stress, material: MohrCoulomb) -> ReturnResult:
    """Return (N, 4) trial stresses to the Mohr-Coulomb yield surface.

    See the module docstring for the algorithm and conventions.  Points with
    ``f(trial) <= 0`` (and below the tension cut-off) are returned unchanged.
    """
    trial = _as_states(trial_stress, "trial_stress")
    stress, region, idx, sub, _ = _solve(trial, material)
    yielded = region != ELASTIC
    plastic = np.zeros_like(trial)
    eq = np.zeros(trial.shape[0])
    if idx.size:
        ep = sub
        ep -= stress[idx]
        ep = ep @ _constants(material).C.T
        plastic[idx] = ep
        sq = ep * ep
        sq[:, 3] *= 2.0  # tensor shear counts twice in e:e
        eq[idx] = np.sqrt((2.0 / 3.0) * sq.sum(axis=1))
    return ReturnResult(stress, yielded, plastic, eq, region)


def consistent_tangent(trial_stress, material: MohrCoulomb) -> np.ndarray:
    """(N, 4, 4) consistent tangent d(stress)/d(strain increment).

    ``C = dR/d(trial) @ D`` for the return map R.  In principal space the
    return is affine on each region, so its Jacobian J is a constant 3x3 per
    region; the in-plane eigenvector rotation adds the spin term
    ``(sig_p - sig_q)/(p - q)`` on the in-plane shear of the eigenframe.  Where
    ``p`` and ``q`` (the in-plane trial principal stresses) coincide, the
    spin term takes its limit ``J_pp - J_pq``.  Acts on tensor-shear
    4-vectors like D: ``d_stress = d_strain @ C[n].T``.
    """
    trial = _as_states(trial_stress, "trial_stress")
    k = _constants(material)
    n = trial.shape[0]
    tangent = np.broadcast_to(k.D, (n, 4, 4)).copy()
    *_, details = _solve(trial, material)
    if details is None:
        return tangent
    sol = details()
    M = sol.idx.size
    # Principal Jacobian in (p, q, z) order, bordered by the spin term so
    # that one product chain gives the whole of dR/dtrial.
    J = np.zeros((M, 4, 4))
    J[:, :3, :3] = k.jac[sol.region, sol.case]
    if sol.clipped is not None:
        J[:, :3, :3][sol.clipped] = 0.0
    ratio = sol.gap_ratio
    limit = np.isnan(ratio)
    ratio[limit] = J[limit, 0, 0] - J[limit, 0, 1]
    J[:, 3, 3] = 2.0 * ratio

    c2, s2 = sol.c2, sol.s2
    # Rows: e_p e_p, e_q e_q, zz, sym(e_p e_q) as 4-vectors, e_p and e_q the
    # trial in-plane eigenvectors.  The first three are the eigenprojectors;
    # the last carries the in-plane shear of the eigenframe.
    basis = np.zeros((M, 4, 4))
    basis[:, 0, 0] = basis[:, 1, 1] = 0.5 * (1 + c2)
    basis[:, 0, 1] = basis[:, 1, 0] = 0.5 * (1 - c2)
    basis[:, 0, 3] = 0.5 * s2
    basis[:, 1, 3] = -0.5 * s2
    basis[:, 2, 2] = 1.0
    basis[:, 3, 0] = -0.5 * s2
    basis[:, 3, 1] = 0.5 * s2
    basis[:, 3, 3] = 0.5 * c2
    # dR/dtrial = sum_ij J_ij B_i (x) (W B_j): the W-weighted contraction
    # picks the eigenframe components of the trial increment.
    dR = np.matmul(basis.transpose(0, 2, 1), np.matmul(J, basis * _W))
    tangent[sol.idx] = (dR.reshape(-1, 4) @ k.D).reshape(M, 4, 4)
    return tangent


def update_stress(stress_old, strain_increment, material: MohrCoulomb) -> ReturnResult:
    """Elastic predictor ``stress_old + d_strain @ D.T`` then :func:`return_map`."""
    stress_old = _as_states(stress_old, "stress_old")
    de = _as_states(strain_increment, "strain_increment")
    D = _constants(material).D
    return return_map(stress_old + de @ D.T, material)

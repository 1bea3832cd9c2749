"""Tests of the three-dimensional Mohr-Coulomb point maths and the 3-D Jaumann update.

Units: Pa.  Tension positive.  6-vectors are [xx, yy, zz, xy, yz, xz], tensor shear.
Pure point maths with no MPI, so unmarked like tests/test_material.py.
"""

import math

import numpy as np
import pytest

from hopper_fenicsx.materials.elastic import elastic_compliance, elastic_stiffness
from hopper_fenicsx.materials.kinematics import jaumann_update, jaumann_update_3d
from hopper_fenicsx.materials.return_map import (
    APEX,
    EDGE_COMPRESSION,
    EDGE_EXTENSION,
    ELASTIC,
    PLANE,
    TENSION_CUTOFF,
    MohrCoulomb,
    consistent_tangent,
    return_map,
)
from hopper_fenicsx.materials.return_map_3d import (
    consistent_tangent_3d,
    principal_stresses_3d,
    return_map_3d,
    update_stress_3d,
    yield_function_3d,
)

W6 = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
ROWS, COLS = (0, 1, 2, 0, 1, 0), (0, 1, 2, 1, 2, 2)  # tensor index of each component


def sand(**kw):
    args = dict(E=20e6, nu=0.3, phi=30.0, psi=0.0, c=0.0)
    args.update(kw)
    return MohrCoulomb(**args)


def to_tensor(s):
    s = np.atleast_2d(s)
    T = np.empty((len(s), 3, 3))
    T[:, ROWS, COLS] = s
    T[:, COLS, ROWS] = s
    return T


def to_states(T):
    return T[:, ROWS, COLS]


def random_rotations(n, rng):
    """n uniformly random proper rotations."""
    Q, R = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    Q = Q * np.sign(np.diagonal(R, axis1=1, axis2=2))[:, None, :]
    Q[np.linalg.det(Q) < 0, :, 0] *= -1.0
    return Q


def rotate(states, R):
    """R s R^T of (N, 6) states; R is (3, 3) or (N, 3, 3)."""
    return to_states(R @ to_tensor(states) @ np.swapaxes(R, -1, -2))


def rotation_operator(R):
    """(6, 6) T with rotate(s, R) = s @ T.T, for one rotation R."""
    return rotate(np.eye(6), R).T


def from_principal(principal, R):
    """(1, 6) state R diag(principal) R^T."""
    return to_states(R @ np.diag(principal)[None] @ R.T)


def random_plane_trials(n, rng):
    """Random (N, 4) trial states around a compressive state, all regions represented;
    a tenth have equal in-plane principal values (the tangent's spin limit)."""
    s = rng.normal(scale=1e5, size=(n, 4))
    s[:, :3] += rng.uniform(-2.0, 0.3, size=(n, 1)) * 1e5
    k = n // 10
    s[:k, 1] = s[:k, 0]
    s[:k, 3] = 0.0
    return s


def random_trials(n, rng, spread=1.0):
    s = rng.normal(scale=1e5 * spread, size=(n, 6))
    s[:, :3] += rng.uniform(-2.0, 0.3, size=(n, 1)) * 1e5
    return s


def embed(s4):
    s6 = np.zeros((len(s4), 6))
    s6[:, :4] = s4
    return s6


def rel_scale(stress):
    return np.abs(stress).max(axis=1) + 1.0


MATERIALS = [
    dict(phi=30.0, psi=5.0, c=3e3),
    dict(phi=40.0, psi=40.0, c=0.0),
    dict(phi=0.0, psi=0.0, c=40e3),  # Tresca
    dict(phi=30.0, psi=5.0, c=20e3, tension_cutoff=5e3),
    dict(phi=25.0, psi=10.0, c=10e3, tension_cutoff=0.0, nu=-0.3),
]


# --------------------------------------------------------------------------
# elasticity


def test_six_component_stiffness():
    E, nu = 20e6, 0.3
    D4, D6 = elastic_stiffness(E, nu), elastic_stiffness(E, nu, components=6)
    C6 = elastic_compliance(E, nu, components=6)
    np.testing.assert_array_equal(D6[:4, :4], D4)
    np.testing.assert_array_equal(elastic_compliance(E, nu, 6)[:4, :4], elastic_compliance(E, nu))
    G = E / (2 * (1 + nu))
    np.testing.assert_allclose(np.diag(D6)[3:], 2 * G, rtol=1e-15)
    np.testing.assert_allclose(D6 @ C6, np.eye(6), atol=1e-14)
    # Isotropic: rotating the strain rotates the stress.
    for R in random_rotations(5, np.random.default_rng(0)):
        T = rotation_operator(R)
        np.testing.assert_allclose(T @ D6, D6 @ T, atol=1e-8 * D6.max())
    with pytest.raises(ValueError):
        elastic_stiffness(E, nu, components=5)


# --------------------------------------------------------------------------
# embedded plane states against the 2-D return map


@pytest.mark.parametrize("kw", MATERIALS)
def test_embedded_plane_states_match_the_2d_return(kw):
    mat = sand(**kw)
    trial = random_plane_trials(20_000, np.random.default_rng(5))
    two, three = return_map(trial, mat), return_map_3d(embed(trial), mat)
    regions = set(np.unique(two.region).tolist())
    expected = {ELASTIC, PLANE, EDGE_COMPRESSION, EDGE_EXTENSION}
    # A cut-off (never above the apex) clips what returns to the apex.
    if mat.tension_cutoff is not None:
        expected.add(TENSION_CUTOFF)
    elif mat.phi > 0:
        expected.add(APEX)
    assert expected <= regions
    np.testing.assert_array_equal(three.region, two.region)
    np.testing.assert_array_equal(three.yielded, two.yielded)
    scale = rel_scale(trial)[:, None]
    assert np.abs(three.stress[:, :4] - two.stress).max(initial=0) <= 1e-12 * scale.max()
    assert np.all(np.abs(three.stress[:, :4] - two.stress) <= 1e-12 * scale)
    np.testing.assert_array_equal(three.stress[:, 4:], 0.0)
    ep_scale = np.abs(two.plastic_strain).max()
    assert np.abs(three.plastic_strain[:, :4] - two.plastic_strain).max() <= 1e-12 * ep_scale
    assert np.abs(three.plastic_strain[:, 4:]).max() <= 1e-14 * ep_scale
    np.testing.assert_allclose(three.equivalent_plastic_strain, two.equivalent_plastic_strain,
                               rtol=1e-11, atol=1e-14 * ep_scale)
    # The tangent's [xx, yy, zz, xy] block is the 2-D tangent; it does not couple the
    # in-plane components to the out-of-plane shears.
    C2, C3 = consistent_tangent(trial, mat), consistent_tangent_3d(embed(trial), mat)
    D = elastic_stiffness(mat.E, mat.nu)
    assert np.abs(C3[:, :4, :4] - C2).max() <= 1e-11 * D.max()
    assert np.abs(C3[:, :4, 4:]).max() <= 1e-12 * D.max()
    assert np.abs(C3[:, 4:, :4]).max() <= 1e-12 * D.max()


# --------------------------------------------------------------------------
# the returned stress and the flow rule


@pytest.mark.parametrize("kw", MATERIALS)
def test_rotated_states_return_rotated(kw):
    mat = sand(**kw)
    rng = np.random.default_rng(8)
    trial = random_trials(3000, rng)
    base, C = return_map_3d(trial, mat), consistent_tangent_3d(trial, mat)
    D = elastic_stiffness(mat.E, mat.nu, components=6)
    for R in random_rotations(3, rng):
        rot = return_map_3d(rotate(trial, R), mat)
        np.testing.assert_array_equal(rot.region, base.region)
        np.testing.assert_allclose(rot.stress, rotate(base.stress, R), rtol=0,
                                   atol=1e-10 * np.abs(trial).max())
        np.testing.assert_allclose(rot.plastic_strain, rotate(base.plastic_strain, R), rtol=0,
                                   atol=1e-10 * np.abs(base.plastic_strain).max())
        np.testing.assert_allclose(rot.equivalent_plastic_strain, base.equivalent_plastic_strain,
                                   rtol=1e-9, atol=1e-15)
        # d(R s R^T) = T C T^-1 d(R e R^T): the tangent rotates with the frame.
        T = rotation_operator(R)
        expected = T @ C @ rotation_operator(R.T)
        np.testing.assert_allclose(consistent_tangent_3d(rotate(trial, R), mat), expected,
                                   rtol=0, atol=1e-9 * D.max())


@pytest.mark.parametrize("kw", [dict(phi=30.0, psi=0.0), dict(phi=35.0, psi=10.0, c=5e3),
                                dict(phi=0.0, c=30e3)])
def test_returned_stress_on_surface_and_plastic_strain_along_the_flow(kw):
    mat = sand(**kw)
    trial = random_trials(20_000, np.random.default_rng(2))
    res = return_map_3d(trial, mat)
    scale = rel_scale(trial)
    f = yield_function_3d(res.stress, mat)
    assert np.all(f <= 1e-10 * scale)
    assert np.all(np.abs(f[res.yielded]) <= 1e-10 * scale[res.yielded])
    assert np.all(yield_function_3d(trial[res.yielded], mat) > 0)
    np.testing.assert_array_equal(res.stress[~res.yielded], trial[~res.yielded])
    np.testing.assert_array_equal(res.plastic_strain[~res.yielded], 0.0)
    D = elastic_stiffness(mat.E, mat.nu, components=6)
    np.testing.assert_allclose(res.plastic_strain @ D.T, trial - res.stress, rtol=0,
                               atol=1e-9 * scale.max())
    ep = res.plastic_strain
    np.testing.assert_allclose(res.equivalent_plastic_strain,
                               np.sqrt(2 / 3 * (ep * ep * W6).sum(axis=1)), rtol=1e-12)
    # In the trial eigenframe (kept by the return) the plastic strain is diagonal and a
    # non-negative combination of the flow directions b of the region's planes.
    w, V = np.linalg.eigh(to_tensor(trial))
    V = V[:, :, ::-1]
    e = np.swapaxes(V, 1, 2) @ to_tensor(ep) @ V
    mag = np.abs(ep).max(axis=1)
    off = np.abs(e - np.diagonal(e, axis1=1, axis2=2)[:, :, None] * np.eye(3)).max(axis=(1, 2))
    assert np.all(off <= 1e-9 * mag)
    spsi = math.sin(math.radians(mat.psi))
    b = np.array([1 + spsi, 0.0, -(1 - spsi)])
    flows = {PLANE: [b], EDGE_COMPRESSION: [b, b[[1, 0, 2]]], EDGE_EXTENSION: [b, b[[0, 2, 1]]]}
    for region, dirs in flows.items():
        sel = res.region == region
        assert sel.sum() > 500
        B = np.stack(dirs, axis=1)
        diag = np.diagonal(e[sel], axis1=1, axis2=2)
        gamma, *_ = np.linalg.lstsq(B, diag.T, rcond=None)
        resid = np.linalg.norm(B @ gamma - diag.T, axis=0) / np.linalg.norm(diag, axis=1)
        assert resid.max() < 1e-9
        assert gamma.min() >= -1e-12 * np.abs(gamma).max()
    # Non-associated: the flow is not the yield normal, whose volumetric part is
    # 2 sin(phi) per unit multiplier against the flow's 2 sin(psi).
    plane = res.region == PLANE
    vol = ep[plane, :3].sum(axis=1)
    spread = np.diagonal(e[plane], axis1=1, axis2=2) @ np.array([1.0, 0.0, -1.0])
    np.testing.assert_allclose(vol / spread, spsi, atol=1e-10)
    if mat.phi > 0:
        assert np.all((res.region == APEX) <= res.yielded)
        apex = res.region == APEX
        assert apex.sum() > 50
        np.testing.assert_allclose(principal_stresses_3d(res.stress[apex]), mat.apex_stress,
                                   rtol=0, atol=1e-9 * scale.max())


def test_screen_near_the_surface_with_close_principal_values():
    """Points a hair from the surface, where the closed-form screen is least accurate
    (two principal values nearly equal), are classified as the exact f says."""
    mat = sand(phi=30.0, psi=5.0, c=5e3)
    rng = np.random.default_rng(17)
    n = 4000
    principal = np.empty((n, 3))
    principal[:, 0] = -40e3
    principal[:, 1] = -40e3 * (1 + rng.uniform(0, 1e-7, n))
    principal[:, 2] = -300e3
    # f is affine in the deviator's scale t at fixed mean stress (t >= 0 keeps the
    # order): put the points at t_root (1 +- 1e-11..1e-9), a hair inside or outside.
    mean = principal.mean(axis=1, keepdims=True)
    diag = np.zeros((n, 6))
    diag[:, :3] = mean
    f0 = yield_function_3d(diag, mat)
    diag[:, :3] = principal
    f1 = yield_function_3d(diag, mat)
    t = -f0 / (f1 - f0) * (1 + rng.choice([-1.0, 1.0], n) * 10 ** rng.uniform(-11, -9, n))
    principal = mean + t[:, None] * (principal - mean)
    R = random_rotations(n, rng)
    trial = to_states(R @ (principal[:, :, None] * np.eye(3)) @ np.swapaxes(R, 1, 2))
    res = return_map_3d(trial, mat)
    f_trial = yield_function_3d(trial, mat)
    assert 0.3 < (f_trial > 0).mean() < 0.7
    np.testing.assert_array_equal(res.yielded, f_trial > 0)
    assert np.all(yield_function_3d(res.stress, mat) <= 1e-10 * rel_scale(trial))


# --------------------------------------------------------------------------
# consistent tangent


HS = np.array([1.0, 0.5, 0.25, 0.125, 0.0625])
DSTRAIN = np.array([3e-4, -2e-4, 1e-4, 4e-4, -2.5e-4, 1.5e-4])


def taylor_errors(mat, trial, dstrain, hs):
    D = elastic_stiffness(mat.E, mat.nu, components=6)
    C = consistent_tangent_3d(trial, mat)[0]
    base = return_map_3d(trial, mat)
    errs, regions = [], []
    for h in hs:
        res = return_map_3d(trial + h * dstrain[None] @ D.T, mat)
        errs.append(np.linalg.norm(res.stress[0] - base.stress[0] - h * (C @ dstrain)))
        regions.append(res.region[0])
    return np.array(errs), base.region[0], regions, C


def slope(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


def test_taylor_elastic_and_apex_states():
    mat = sand(phi=30.0, psi=10.0, c=5e3)
    R = random_rotations(1, np.random.default_rng(1))[0]
    errs, region, regions, C = taylor_errors(mat, from_principal((-100e3, -150e3, -120e3), R),
                                             DSTRAIN, HS)
    assert region == ELASTIC and all(r == ELASTIC for r in regions)
    np.testing.assert_array_equal(C, elastic_stiffness(mat.E, mat.nu, components=6))
    assert errs.max() <= 1e-9 * np.linalg.norm(C @ DSTRAIN)
    trial = from_principal((50e3, 20e3, 10e3), R)
    assert return_map_3d(trial, mat).region[0] == APEX
    np.testing.assert_array_equal(consistent_tangent_3d(trial, mat), 0.0)


@pytest.mark.parametrize(
    "principal, kw, expected",
    [
        ((-50e3, -120e3, -350e3), dict(), PLANE),
        ((-40e3, -45e3, -350e3), dict(), EDGE_COMPRESSION),
        ((-40e3, -300e3, -310e3), dict(), EDGE_EXTENSION),
        ((8e3, -20e3, -40e3), dict(c=20e3, tension_cutoff=5e3), TENSION_CUTOFF),
        ((9e3, 8e3, -40e3), dict(c=20e3, tension_cutoff=5e3), TENSION_CUTOFF),  # two clipped
        # Two nearly equal trial principal values: the spin ratio at its limit (gap
        # 1e-14) and computed across a small gap (1e-7), on either edge.
        ((-40e3, -40e3 * (1 + 1e-14), -350e3), dict(), EDGE_COMPRESSION),
        ((-40e3, -40e3 * (1 + 1e-7), -350e3), dict(), EDGE_COMPRESSION),
        ((-40e3, -300e3, -300e3 * (1 + 1e-14)), dict(), EDGE_EXTENSION),
        # s1 clipped, s2 = s3 elastic: a limit of 1, not 0.
        ((8e3, -20e3, -20e3 * (1 + 1e-14)), dict(c=20e3, tension_cutoff=5e3), TENSION_CUTOFF),
    ],
)
@pytest.mark.parametrize("psi", [0.0, 12.0])
def test_taylor_plastic_states(principal, kw, expected, psi):
    mat = sand(**{**dict(phi=30.0, psi=psi, c=5e3), **kw})
    rng = np.random.default_rng(int(abs(principal[1])) % 1000)
    for R in random_rotations(3, rng):
        trial = from_principal(principal, R)
        errs, region, regions, _ = taylor_errors(mat, trial, DSTRAIN * 0.1, HS)
        assert region == expected and all(r == expected for r in regions)
        assert errs.min() > 1e-9 * np.abs(trial).max()  # far above rounding
        assert slope(HS, errs) >= 1.8
        # Leaving out the tangent must be visibly worse: rate 1.
        D = elastic_stiffness(mat.E, mat.nu, components=6)
        base = return_map_3d(trial, mat).stress[0]
        first = [np.linalg.norm(return_map_3d(trial + h * (0.1 * DSTRAIN[None]) @ D.T,
                                              mat).stress[0] - base) for h in HS]
        assert slope(HS, np.array(first)) < 1.2


@pytest.mark.parametrize("kw", MATERIALS)
def test_tangent_matches_central_differences_over_cloud(kw):
    mat = sand(**kw)
    D = elastic_stiffness(mat.E, mat.nu, components=6)
    trial = random_trials(3000, np.random.default_rng(13))
    C = consistent_tangent_3d(trial, mat)
    base = return_map_3d(trial, mat)
    h = 1e-8
    ok = np.ones(len(trial), dtype=bool)
    fd = np.empty_like(C)
    for j in range(6):
        de = np.zeros(6)
        de[j] = h
        plus, minus = return_map_3d(trial + de @ D.T, mat), return_map_3d(trial - de @ D.T, mat)
        fd[:, :, j] = (plus.stress - minus.stress) / (2 * h)
        ok &= (plus.region == base.region) & (minus.region == base.region)
    assert ok.mean() > 0.99
    assert (np.abs(fd - C)[ok].max(axis=(1, 2)) / D.max()).max() < 1e-5
    WC = W6[None, :, None] * C
    asym = np.abs(WC - WC.transpose(0, 2, 1))[base.yielded].max(axis=(1, 2))
    if mat.psi == mat.phi and mat.tension_cutoff is None:
        assert asym.max() <= 1e-9 * D.max()  # associated: a symmetric 4th-order tensor
    else:
        assert asym.max() > 1e-3 * D.max()


def test_update_stress_is_return_of_elastic_predictor():
    mat = sand(phi=30.0, psi=5.0, c=3e3)
    rng = np.random.default_rng(4)
    old, de = random_trials(500, rng, spread=0.3), rng.normal(scale=1e-3, size=(500, 6))
    D = elastic_stiffness(mat.E, mat.nu, components=6)
    np.testing.assert_array_equal(update_stress_3d(old, de, mat).stress,
                                  return_map_3d(old + de @ D.T, mat).stress)


def test_empty_and_malformed_input():
    mat = sand()
    res = return_map_3d(np.zeros((0, 6)), mat)
    assert res.stress.shape == (0, 6) and res.region.shape == (0,)
    assert consistent_tangent_3d(np.zeros((0, 6)), mat).shape == (0, 6, 6)
    assert principal_stresses_3d(np.zeros((0, 6))).shape == (0, 3)
    with pytest.raises(ValueError):
        return_map_3d(np.zeros((3, 4)), mat)
    with pytest.raises(ValueError):
        jaumann_update_3d(np.zeros((3, 6)), np.zeros((3, 2, 2)), 0.1)


# --------------------------------------------------------------------------
# Jaumann rotation


def skew(axis):
    x, y, z = axis
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def invariants(s):
    T = to_tensor(s)
    return (np.trace(T, axis1=1, axis2=2), (T * T).sum(axis=(1, 2)), np.linalg.det(T))


def test_jaumann_3d_rigid_rotation_keeps_invariants_to_second_order():
    rng = np.random.default_rng(6)
    s0 = random_trials(50, rng)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    omega = 0.8
    L = np.broadcast_to(omega * skew(axis), (50, 3, 3))
    tr0, sq0, det0 = invariants(s0)
    scale = np.abs(s0).max(axis=1)
    drift, miss = [], []
    for dt in (1e-2, 5e-3, 2.5e-3):
        s = jaumann_update_3d(s0, L, dt)
        tr, sq, det = invariants(s)
        np.testing.assert_allclose(tr, tr0, rtol=0, atol=1e-12 * scale.max())
        # |s|^2 grows by exactly dt^2 |w s - s w|^2.
        ws = to_tensor(s - s0)
        np.testing.assert_allclose(sq - sq0, (ws * ws).sum(axis=(1, 2)), rtol=1e-6)
        drift.append(np.abs(np.stack([sq - sq0, det - det0])).max(axis=1)
                     / np.array([sq0.max(), np.abs(det0).max()]))
        # Against the exact rotation exp(w dt) s exp(w dt)^T (Rodrigues).
        K = skew(axis)
        Q = np.eye(3) + math.sin(omega * dt) * K + (1 - math.cos(omega * dt)) * K @ K
        miss.append(np.abs(s - rotate(s0, Q)).max() / scale.max())
    drift, miss = np.array(drift), np.array(miss)
    # Second order per step: halving dt quarters the change.
    np.testing.assert_allclose(drift[:-1] / drift[1:], 4.0, rtol=0.05)
    np.testing.assert_allclose(miss[:-1] / miss[1:], 4.0, rtol=0.05)
    assert miss[0] < (omega * 1e-2) ** 2 * 4


def test_jaumann_3d_in_plane_spin_equals_the_2d_update():
    rng = np.random.default_rng(9)
    n = 200
    s4 = random_plane_trials(n, rng)
    L2 = rng.normal(size=(n, 2, 2))
    L3 = np.zeros((n, 3, 3))
    L3[:, :2, :2] = L2
    # Out-of-plane stretching has no spin and must not matter.
    L3[:, 2, 2] = rng.normal(size=n)
    L3[:, 0, 2] = L3[:, 2, 0] = rng.normal(size=n)
    dt = rng.uniform(1e-4, 1e-2, n)
    out3 = jaumann_update_3d(embed(s4), L3, dt)
    out2 = jaumann_update(s4, L2, dt)
    np.testing.assert_allclose(out3[:, :4], out2, rtol=0, atol=1e-14 * np.abs(s4).max())
    np.testing.assert_array_equal(out3[:, 4:], 0.0)
    # Scalar dt as well.
    np.testing.assert_allclose(jaumann_update_3d(embed(s4), L3, 1e-3)[:, :4],
                               jaumann_update(s4, L2, 1e-3), rtol=0, atol=1e-14 * np.abs(s4).max())

"""Tests of the Mohr-Coulomb point maths and stress-rate helpers.

Units: Pa.  Tension positive.  4-vectors are [xx, yy, zz, xy], tensor shear.
"""

import math

import numpy as np
import pytest

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.materials.elastic import elastic_compliance, elastic_stiffness
from hopper_fenicsx.materials.kinematics import jaumann_update
from hopper_fenicsx.materials.newtonian import viscous_stress
from hopper_fenicsx.materials.return_map import (
    APEX,
    EDGE_COMPRESSION,
    EDGE_EXTENSION,
    ELASTIC,
    PLANE,
    TENSION_CUTOFF,
    MohrCoulomb,
    consistent_tangent,
    principal_stresses,
    return_map,
    update_stress,
    yield_function,
)

W = np.array([1.0, 1.0, 1.0, 2.0])  # tensor-shear weights of a double contraction


def sand(**kw):
    args = dict(E=20e6, nu=0.3, phi=30.0, psi=0.0, c=0.0)
    args.update(kw)
    return MohrCoulomb(**args)


def rotate(stress, angle):
    """In-plane rotation Q s Q^T of (N, 4) states by `angle` (radians)."""
    c, s = math.cos(angle), math.sin(angle)
    Q = np.array([[c, -s], [s, c]])
    out = np.array(stress, dtype=float, copy=True)
    for n, v in enumerate(out):
        T = Q @ np.array([[v[0], v[3]], [v[3], v[1]]]) @ Q.T
        out[n, [0, 1, 3]] = T[0, 0], T[1, 1], T[0, 1]
    return out


def from_principal(principal, angle=0.0, zz_index=2):
    """A 4-vector state with the given three principal values.

    `zz_index` says which of the three goes to zz; the other two are the
    in-plane ones, rotated by `angle`.
    """
    principal = np.asarray(principal, dtype=float)
    in_plane = [principal[i] for i in range(3) if i != zz_index]
    s = np.array([[in_plane[0], in_plane[1], principal[zz_index], 0.0]])
    return rotate(s, angle)


def random_trials(n, mat, rng, spread=1.0):
    """Random trial stresses around a compressive state, all regions represented."""
    scale = 1e5
    s = rng.normal(scale=scale * spread, size=(n, 4))
    s[:, :3] += rng.uniform(-2.0, 0.3, size=(n, 1)) * scale
    return s


def rel_scale(stress):
    return np.abs(stress).max(axis=1) + 1.0


# --------------------------------------------------------------------------
# parameters and elasticity


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(E=0.0), "material.E"),
        (dict(E=-1.0), "material.E"),
        (dict(E=float("nan")), "material.E"),
        (dict(nu=0.5), "material.nu"),
        (dict(nu=-1.0), "material.nu"),
        (dict(phi=90.0), "material.phi"),
        (dict(phi=-1.0), "material.phi"),
        (dict(psi=31.0), "material.psi"),
        (dict(psi=-0.5), "material.psi"),
        (dict(c=-1.0), "material.c"),
        (dict(c=1e3, tension_cutoff=-1.0), "material.tension_cutoff"),
        (dict(c=1e3, tension_cutoff=1e4), "material.tension_cutoff"),  # above apex 1732 Pa
    ],
)
def test_invalid_parameters_name_the_field(kw, field):
    with pytest.raises(SceneError) as err:
        sand(**kw)
    assert err.value.field == field


def test_moduli_and_stiffness():
    mat = sand(E=10e6, nu=0.25)
    G, lam, K = mat.shear_modulus, mat.lame_lambda, mat.bulk_modulus
    assert G == pytest.approx(4e6, rel=1e-14)
    assert lam == pytest.approx(4e6, rel=1e-14)
    assert K == pytest.approx(lam + 2 * G / 3, rel=1e-14)
    D = elastic_stiffness(mat.E, mat.nu)
    assert D[3, 3] == pytest.approx(2 * G, rel=1e-14)
    assert D[0, 0] == pytest.approx(lam + 2 * G, rel=1e-14)
    assert D[0, 1] == pytest.approx(lam, rel=1e-14)
    np.testing.assert_allclose(D @ elastic_compliance(mat.E, mat.nu), np.eye(4), atol=1e-14)
    # Pure shear gamma: tensor strain gamma/2, stress G gamma.
    gamma = 1e-3
    assert (np.array([0, 0, 0, gamma / 2]) @ D.T)[3] == pytest.approx(G * gamma, rel=1e-14)


# --------------------------------------------------------------------------
# (a) plane-strain compression


def drive_plane_strain_compression(mat, confining, d_eyy, steps):
    """Single point: sxx held at `confining`, eyy driven, ezz = 0, no shear.

    Returns the sequence of stresses and yielded flags.  The lateral strain
    increment is found by Newton's method with the consistent tangent.
    """
    D = elastic_stiffness(mat.E, mat.nu)
    stress = np.full((1, 4), confining)
    stress[0, 3] = 0.0
    history, yielded = [], []
    for _ in range(steps):
        d_exx = 0.0
        for _ in range(25):
            de = np.array([[d_exx, d_eyy, 0.0, 0.0]])
            trial = stress + de @ D.T
            res = return_map(trial, mat)
            r = res.stress[0, 0] - confining
            if abs(r) <= 1e-11 * abs(confining):
                break
            d_exx -= r / consistent_tangent(trial, mat)[0, 0, 0]
        else:
            raise AssertionError("lateral stress control did not converge")
        stress = res.stress
        history.append(stress[0].copy())
        yielded.append(bool(res.yielded[0]))
    return np.array(history), np.array(yielded)


@pytest.mark.parametrize("phi, psi", [(30.0, 0.0), (40.0, 10.0), (25.0, 25.0)])
def test_plane_strain_compression_fails_at_mohr_coulomb_ratio(phi, psi):
    mat = sand(phi=phi, psi=psi)
    confining = -100e3
    sphi = math.sin(math.radians(phi))
    ratio_mc = (1 + sphi) / (1 - sphi)
    d_eyy = -2e-4
    history, yielded = drive_plane_strain_compression(mat, confining, d_eyy, steps=120)
    principal = principal_stresses(history)
    ratio = principal[:, 2] / principal[:, 0]  # major / minor compressive magnitude
    assert yielded.any() and not yielded[0]
    first = int(np.argmax(yielded))
    assert np.all(ratio[:first] < ratio_mc)
    np.testing.assert_allclose(ratio[yielded], ratio_mc, rtol=1e-8)
    if phi == 30.0:
        assert ratio_mc == pytest.approx(3.0, rel=1e-14)
    # Onset where plane-strain elasticity (sxx fixed, ezz = 0) predicts it.
    e_plane = mat.E / (1 - mat.nu**2)
    eyy_onset = confining * (ratio_mc - 1) / e_plane
    assert first * d_eyy > eyy_onset >= (first + 1) * d_eyy
    # sxx held, szz stays the intermediate principal stress.
    np.testing.assert_allclose(history[:, 0], confining, rtol=1e-10)
    assert np.all((history[:, 2] < history[:, 0]) & (history[:, 2] > history[:, 1]))


# --------------------------------------------------------------------------
# (b) admissibility over a random cloud


@pytest.mark.parametrize(
    "kw",
    [
        dict(phi=30.0, psi=0.0, c=0.0),
        dict(phi=30.0, psi=10.0, c=5e3),
        dict(phi=35.0, psi=35.0, c=0.0),
        dict(phi=20.0, psi=5.0, c=20e3, nu=-0.5),
        dict(phi=0.0, psi=0.0, c=30e3),
        dict(phi=89.9, psi=20.0, c=1e3),
    ],
)
def test_returned_stress_is_admissible_and_on_surface_when_yielded(kw):
    mat = sand(**kw)
    rng = np.random.default_rng(42)
    trial = random_trials(40_000, mat, rng)
    res = return_map(trial, mat)
    assert np.all(np.isfinite(res.stress))
    scale = rel_scale(trial)
    f = yield_function(res.stress, mat)
    assert np.all(f <= 1e-10 * scale)
    assert np.all(np.abs(f[res.yielded]) <= 1e-10 * scale[res.yielded])
    # Elastic points are untouched; yielded ones were outside.
    np.testing.assert_array_equal(res.stress[~res.yielded], trial[~res.yielded])
    assert np.all(yield_function(trial[res.yielded], mat) > 0)
    assert np.all((res.region == ELASTIC) == ~res.yielded)
    regions = set(np.unique(res.region).tolist())
    assert {ELASTIC, PLANE, EDGE_COMPRESSION, EDGE_EXTENSION} <= regions
    if mat.phi > 0:
        assert APEX in regions
    # Plastic strain = D^-1 (trial - stress).
    D = elastic_stiffness(mat.E, mat.nu)
    np.testing.assert_allclose(res.plastic_strain @ D.T, trial - res.stress, atol=1e-9 * scale.max())
    ep = res.plastic_strain
    np.testing.assert_allclose(
        res.equivalent_plastic_strain, np.sqrt(2 / 3 * (ep * ep * W).sum(axis=1)), rtol=1e-12
    )


def principal_multipliers(trial_p, stress_p, mat, region):
    """Solve trial - stress = D_p sum_i dgamma_i b_i (principal, sorted).

    Returns (multipliers, relative residual).
    """
    spsi = math.sin(math.radians(mat.psi))
    lam, G = mat.lame_lambda, mat.shear_modulus
    Dp = lam * np.ones((3, 3)) + 2 * G * np.eye(3)
    b_main = np.array([1 + spsi, 0.0, -(1 - spsi)])
    if region == PLANE:
        B = b_main[:, None]
    elif region == EDGE_COMPRESSION:
        B = np.stack([b_main, b_main[[1, 0, 2]]], axis=1)
    else:
        B = np.stack([b_main, b_main[[0, 2, 1]]], axis=1)
    A = Dp @ B
    rhs = (trial_p - stress_p).T
    dg, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    resid = np.linalg.norm(A @ dg - rhs, axis=0) / (np.linalg.norm(rhs, axis=0) + 1e-300)
    return dg.T, resid


@pytest.mark.parametrize("kw", [dict(phi=30.0, psi=0.0), dict(phi=40.0, psi=15.0, c=10e3)])
def test_flow_rule_multipliers_are_nonnegative(kw):
    """Plane and edge returns obey the flow rule with dgamma_i >= 0."""
    mat = sand(**kw)
    rng = np.random.default_rng(3)
    trial = random_trials(20_000, mat, rng)
    res = return_map(trial, mat)
    # The trial eigenframe is kept, so sorted principal values pair up.
    tp, sp = principal_stresses(trial), principal_stresses(res.stress)
    for region in (PLANE, EDGE_COMPRESSION, EDGE_EXTENSION):
        sel = res.region == region
        assert sel.sum() > 100
        dg, resid = principal_multipliers(tp[sel], sp[sel], mat, region)
        assert resid.max() < 1e-9
        assert dg.min() >= -1e-12 * np.abs(dg).max()
    sel = res.region == APEX
    np.testing.assert_allclose(sp[sel], mat.apex_stress, rtol=1e-12, atol=1e-9)


def test_associated_return_is_the_closest_point_in_energy_norm():
    """For psi = phi the return is the energy-norm projection on a convex set:
    (trial - s*) : C : (tau - s*) <= 0 for every admissible tau."""
    mat = sand(phi=30.0, psi=30.0, c=5e3)
    C4 = elastic_compliance(mat.E, mat.nu)
    rng = np.random.default_rng(7)
    trial = random_trials(3000, mat, rng)
    res = return_map(trial, mat)
    assert len(set(res.region.tolist())) == 5
    # Admissible comparison points: far (returned random states) and near
    # (returned small perturbations of the answers themselves).
    far = return_map(random_trials(2000, mat, rng), mat).stress
    worst = 0.0
    for k in range(5):
        near = return_map(res.stress + rng.normal(scale=2e3, size=res.stress.shape), mat).stress
        strain = (trial - res.stress) @ C4.T * W  # (N, 4) weighted
        lhs = strain @ far.T - (strain * res.stress).sum(axis=1)[:, None]
        near_lhs = (strain * (near - res.stress)).sum(axis=1)
        norm = np.linalg.norm(trial - res.stress, axis=1) * 1e5 / mat.E + 1e-30
        worst = max(worst, (lhs / norm[:, None]).max(), (near_lhs / norm).max())
    assert worst < 1e-9


# --------------------------------------------------------------------------
# (c) edges and apex, equal principal values


@pytest.mark.parametrize("c", [0.0, 8e3])
def test_edges_and_apex_with_equal_principal_values(c):
    mat = sand(phi=30.0, psi=10.0, c=c)
    apex = mat.apex_stress
    cases = [
        # principal trial, expected region
        ((-50e3, -50e3, -400e3), EDGE_COMPRESSION),  # s1 = s2
        ((-20e3, -300e3, -300e3), EDGE_EXTENSION),  # s2 = s3
        ((5e3, 5e3, -30e3), EDGE_COMPRESSION),  # mean compressive: still reaches the edge
        ((60e3, -10e3, -10e3), EDGE_EXTENSION),  # tensile mean, still the edge
        ((30e3, 30e3, 10e3), APEX),
        ((60e3, 20e3, 20e3), APEX),
        ((40e3, 40e3, 40e3), APEX),  # hydrostatic tension: three equal
        ((apex + 1.0, apex + 1.0, apex + 1.0), APEX),
        ((-80e3, -80e3, -80e3), ELASTIC),
    ]
    for principal, expected in cases:
        for zz_index in range(3):
            for angle in (0.0, 0.3, math.pi / 4, math.pi / 2):
                trial = from_principal(principal, angle, zz_index)
                res = return_map(trial, mat)
                s = res.stress
                assert np.all(np.isfinite(s)) and np.all(np.isfinite(res.plastic_strain))
                assert res.region[0] == expected, (principal, zz_index, angle)
                f = yield_function(s, mat)[0]
                if expected == ELASTIC:
                    np.testing.assert_array_equal(s, trial)
                    continue
                assert abs(f) <= 1e-10 * 4e5
                sp = principal_stresses(s)[0]
                if expected in (EDGE_COMPRESSION, EDGE_EXTENSION):
                    if expected == EDGE_COMPRESSION:
                        assert sp[0] - sp[1] <= 1e-9 * 4e5 and sp[1] > sp[2]
                    else:
                        assert sp[1] - sp[2] <= 1e-9 * 4e5 and sp[0] > sp[1]
                    # Correct, not just admissible: the flow rule holds with
                    # two non-negative multipliers.
                    dg, resid = principal_multipliers(np.array([sorted(principal, reverse=True)]),
                                                      sp[None], mat, expected)
                    assert resid[0] < 1e-9 and dg.min() >= 0
                else:
                    if c == 0.0:
                        assert np.all(s == 0.0)  # exactly zero, not smoothed
                    else:
                        np.testing.assert_allclose(s[0, :3], apex, rtol=1e-13)
                        assert abs(s[0, 3]) <= 1e-12 * apex


def test_trial_exactly_on_edge_line_gives_edge_values():
    """A trial with s1 = s2 = s3 + d returns onto the edge (s1 = s2) with the
    values of the closed form on that edge."""
    mat = sand(phi=30.0, psi=0.0, c=0.0)
    sphi = math.sin(math.radians(30.0))
    trial = from_principal((-100e3, -100e3, -500e3))
    s = principal_stresses(return_map(trial, mat).stress)[0]
    assert s[0] == s[1]
    assert s[2] / s[0] == pytest.approx((1 + sphi) / (1 - sphi), rel=1e-12)


# --------------------------------------------------------------------------
# (d) dilatancy


@pytest.mark.parametrize("psi", [0.0, 10.0, 30.0])
def test_plastic_strain_obeys_dilatancy(psi):
    mat = sand(phi=30.0, psi=psi, c=2e3)
    rng = np.random.default_rng(11)
    trial = random_trials(20_000, mat, rng)
    res = return_map(trial, mat)
    ep = res.plastic_strain
    vol = ep[:, :3].sum(axis=1)
    ep_principal = principal_stresses(ep)  # same routine sorts any symmetric state
    plane = res.region == PLANE
    assert plane.sum() > 1000
    e1, e2, e3 = ep_principal[plane].T
    mag = np.abs(ep_principal[plane]).max(axis=1)
    # Tension positive: (e1 + e3) / (e1 - e3) = sin(psi), dilation > 0.
    np.testing.assert_allclose((e1 + e3) / (e1 - e3), math.sin(math.radians(psi)), atol=1e-10)
    assert np.all(np.abs(e2) <= 1e-10 * mag)
    assert np.all(e1 > 0) and np.all(e3 < 0)
    if psi == 0.0:
        not_apex = res.region != APEX
        assert np.all(np.abs(vol[not_apex]) <= 1e-12 * np.abs(ep[not_apex]).max(axis=1) + 1e-300)
    else:
        assert np.all(vol[plane] > 0)


# --------------------------------------------------------------------------
# (e) Tresca and phi near 90 degrees


@pytest.mark.parametrize("kw", [dict(phi=0.0, psi=0.0, c=50e3), dict(phi=89.9, psi=0.0, c=0.0),
                                dict(phi=89.9, psi=89.9, c=1e3)])
def test_limiting_friction_angles(kw):
    mat = sand(**kw)
    rng = np.random.default_rng(5)
    trial = random_trials(20_000, mat, rng)
    with np.errstate(all="raise"):
        res = return_map(trial, mat)
        C = consistent_tangent(trial, mat)
    assert np.all(np.isfinite(res.stress)) and np.all(np.isfinite(C))
    scale = rel_scale(trial)
    f = yield_function(res.stress, mat)
    assert np.all(f <= 1e-10 * scale)
    assert np.all(np.abs(f[res.yielded]) <= 1e-10 * scale[res.yielded])
    if mat.phi == 0.0:
        assert not np.any(res.region == APEX)
        sp = principal_stresses(res.stress[res.yielded])
        np.testing.assert_allclose(sp[:, 0] - sp[:, 2], 2 * mat.c, rtol=1e-10)


# --------------------------------------------------------------------------
# (f) elastic unloading


def test_unloading_from_yielded_state_is_elastic():
    mat = sand(phi=30.0, psi=5.0, c=1e3)
    D = elastic_stiffness(mat.E, mat.nu)
    rng = np.random.default_rng(2)
    trial = random_trials(5000, mat, rng)
    first = return_map(trial, mat)
    yielded = first.stress[first.yielded]
    assert yielded.shape[0] > 1000
    # Unload: shrink the deviator by 20 % and add 1 % extra compression.
    mean = yielded[:, :3].mean(axis=1, keepdims=True)
    dstress = np.zeros_like(yielded)
    dstress[:, :3] = -0.2 * (yielded[:, :3] - mean) - 0.01 * np.abs(mean)
    dstress[:, 3] = -0.2 * yielded[:, 3]
    de = dstress @ elastic_compliance(mat.E, mat.nu).T
    res = update_stress(yielded, de, mat)
    assert not res.yielded.any()
    assert np.all(res.region == ELASTIC)
    assert np.all(res.plastic_strain == 0) and np.all(res.equivalent_plastic_strain == 0)
    np.testing.assert_array_equal(res.stress, yielded + de @ D.T)
    np.testing.assert_allclose(res.stress - yielded, de @ D.T, rtol=0, atol=1e-9 * np.abs(yielded).max())


def test_update_stress_is_return_of_elastic_predictor():
    mat = sand(psi=5.0)
    D = elastic_stiffness(mat.E, mat.nu)
    rng = np.random.default_rng(9)
    s0 = return_map(random_trials(1000, mat, rng), mat).stress
    de = rng.normal(scale=2e-3, size=(1000, 4))
    a = update_stress(s0, de, mat)
    b = return_map(s0 + de @ D.T, mat)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


# --------------------------------------------------------------------------
# (g) frame and ordering independence


def invariants(stress):
    return principal_stresses(stress)


def test_equal_principal_values_in_any_component_give_same_result():
    mat = sand(phi=30.0, psi=10.0, c=3e3)
    for principal in [(-50e3, -50e3, -400e3), (-20e3, -300e3, -300e3), (10e3, 10e3, 10e3),
                      (-60e3, -60e3, -60e3 + 1e-3), (-1e5, -1e5, -1e5)]:
        results = []
        for perm in [(0, 1, 2), (1, 2, 0), (2, 0, 1), (1, 0, 2)]:
            pr = np.asarray(principal)[list(perm)]
            for zz_index in range(3):
                results.append(invariants(return_map(from_principal(pr, 0.0, zz_index), mat).stress)[0])
        results = np.array(results)
        np.testing.assert_allclose(results, np.broadcast_to(results[0], results.shape), rtol=0,
                                   atol=1e-10 * 4e5)


def test_rotated_frames_give_rotated_results():
    mat = sand(phi=35.0, psi=5.0, c=2e3)
    rng = np.random.default_rng(4)
    trial = random_trials(500, mat, rng)
    base = return_map(trial, mat)
    for angle in (0.1, 1.0, math.pi / 2, 2.5):
        rot = return_map(rotate(trial, angle), mat)
        np.testing.assert_array_equal(rot.region, base.region)
        np.testing.assert_allclose(rot.stress, rotate(base.stress, angle), rtol=0,
                                   atol=1e-9 * np.abs(trial).max())
        np.testing.assert_allclose(rot.plastic_strain, rotate(base.plastic_strain, angle), rtol=0,
                                   atol=1e-9 * np.abs(base.plastic_strain).max())
        np.testing.assert_allclose(rot.equivalent_plastic_strain, base.equivalent_plastic_strain,
                                   rtol=1e-9, atol=1e-15)


# --------------------------------------------------------------------------
# consistent tangent


def taylor_errors(mat, trial, dstrain, hs):
    D = elastic_stiffness(mat.E, mat.nu)
    trial = np.atleast_2d(trial)
    C = consistent_tangent(trial, mat)[0]
    base = return_map(trial, mat)
    errs, regions = [], []
    for h in hs:
        res = return_map(trial + h * dstrain[None] @ D.T, mat)
        errs.append(np.linalg.norm(res.stress[0] - base.stress[0] - h * (C @ dstrain)))
        regions.append(res.region[0])
    return np.array(errs), base.region[0], regions, C


def slope(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


HS = np.array([1.0, 0.5, 0.25, 0.125, 0.0625])


def test_taylor_elastic_state_is_exact():
    mat = sand()
    trial = from_principal((-100e3, -150e3, -120e3), 0.4)
    dstrain = np.array([1e-4, -2e-4, 0.0, 1.5e-4])
    errs, region, regions, C = taylor_errors(mat, trial, dstrain, HS)
    assert region == ELASTIC and all(r == ELASTIC for r in regions)
    np.testing.assert_array_equal(C, elastic_stiffness(mat.E, mat.nu))
    # R is linear here: the remainder is rounding only, far below h.
    assert errs.max() <= 1e-9 * np.linalg.norm(C @ dstrain)


@pytest.mark.parametrize(
    "principal, angle, zz_index, expected",
    [
        ((-50e3, -120e3, -350e3), 0.3, 1, PLANE),  # zz intermediate
        ((-50e3, -120e3, -350e3), 1.1, 0, PLANE),  # zz major
        ((-40e3, -45e3, -350e3), 0.7, 1, EDGE_COMPRESSION),  # p and zz meet on the edge
        ((-40e3, -300e3, -310e3), 0.2, 2, EDGE_EXTENSION),  # q and zz meet on the edge
    ],
)
@pytest.mark.parametrize("psi", [0.0, 12.0])
def test_taylor_plastic_states(principal, angle, zz_index, expected, psi):
    mat = sand(phi=30.0, psi=psi, c=5e3)
    trial = from_principal(principal, angle, zz_index)
    # A shear increment turns the principal axes: R is then truly nonlinear.
    dstrain = np.array([3e-4, -2e-4, 0.0, 4e-4])
    errs, region, regions, _ = taylor_errors(mat, trial, dstrain, HS)
    assert region == expected and all(r == expected for r in regions)
    assert errs.min() > 1e-9 * np.abs(trial).max()  # far above rounding (~1e-16 x scale)
    assert slope(HS, errs) >= 1.8
    # First-order Taylor (tangent omitted) must be visibly worse: rate 1.
    D = elastic_stiffness(mat.E, mat.nu)
    base = return_map(trial, mat).stress[0]
    first = [np.linalg.norm(return_map(trial + h * dstrain[None] @ D.T, mat).stress[0] - base) for h in HS]
    assert slope(HS, np.array(first)) < 1.2


def test_tangent_edge_with_equal_in_plane_values_and_apex():
    mat = sand(phi=30.0, psi=10.0, c=5e3)
    # Equal in-plane values on the compression edge: the spin term is its limit.
    trial = from_principal((-40e3, -40e3, -350e3), 0.0, 2)
    dstrain = np.array([3e-4, -2e-4, 0.0, 4e-4]) * 0.05
    errs, region, regions, C = taylor_errors(mat, trial, dstrain, HS)
    assert region == EDGE_COMPRESSION and all(r == EDGE_COMPRESSION for r in regions)
    assert np.all(np.isfinite(C))
    assert errs.max() <= 1e-8 * np.linalg.norm(C @ dstrain) + 1e-9
    # Apex: the returned stress does not move.
    C = consistent_tangent(from_principal((50e3, 20e3, 10e3), 0.3), mat)
    np.testing.assert_array_equal(C, 0.0)


@pytest.mark.parametrize("kw", [dict(phi=30.0, psi=10.0, c=5e3), dict(phi=0.0, c=40e3),
                                dict(phi=40.0, psi=40.0, c=0.0)])
def test_tangent_matches_finite_differences_over_cloud(kw):
    mat = sand(**kw)
    D = elastic_stiffness(mat.E, mat.nu)
    rng = np.random.default_rng(13)
    trial = random_trials(4000, mat, rng)
    C = consistent_tangent(trial, mat)
    base = return_map(trial, mat)
    h = 1e-8
    ok = np.ones(len(trial), dtype=bool)
    fd = np.empty_like(C)
    for j in range(4):
        de = np.zeros(4)
        de[j] = h
        plus = return_map(trial + de @ D.T, mat)
        minus = return_map(trial - de @ D.T, mat)
        fd[:, :, j] = (plus.stress - minus.stress) / (2 * h)
        ok &= (plus.region == base.region) & (minus.region == base.region)
    assert ok.mean() > 0.99
    err = np.abs(fd - C)[ok].max(axis=(1, 2)) / np.abs(D).max()
    assert err.max() < 1e-5
    # Associated flow: the tangent is a symmetric 4th-order tensor, i.e.
    # diag(W) C is a symmetric matrix (tensor-shear components).
    if mat.psi == mat.phi:
        WC = W[None, :, None] * C
        np.testing.assert_allclose(WC, WC.transpose(0, 2, 1), rtol=0, atol=1e-9 * np.abs(D).max())
    else:
        WC = W[None, :, None] * C
        plastic = base.region != ELASTIC
        assert np.abs(WC - WC.transpose(0, 2, 1))[plastic].max() > 1e-3 * np.abs(D).max()


# --------------------------------------------------------------------------
# tension cut-off


def test_tension_cutoff_clips_and_stays_admissible():
    mat = sand(phi=30.0, psi=5.0, c=20e3, tension_cutoff=5e3)
    rng = np.random.default_rng(21)
    trial = random_trials(20_000, mat, rng, spread=0.5)
    res = return_map(trial, mat)
    sp = principal_stresses(res.stress)
    assert np.all(sp[:, 0] <= 5e3 * (1 + 1e-12))
    assert np.all(yield_function(res.stress, mat) <= 1e-10 * rel_scale(trial))
    assert (res.region == TENSION_CUTOFF).sum() > 100
    assert np.all(res.yielded[res.region == TENSION_CUTOFF])
    assert np.all(np.isfinite(consistent_tangent(trial, mat)))


# --------------------------------------------------------------------------
# viscous stress


def test_viscous_simple_shear():
    mu, g = 3.7, 2.5e-2
    L = np.array([[[0.0, g], [0.0, 0.0]]])
    s = viscous_stress(L, mu)
    assert s[0, 3] == pytest.approx(mu * g, rel=1e-10)
    np.testing.assert_allclose(s[0, :3], 0.0, atol=1e-14)


def test_viscous_dilation_uses_3d_trace():
    mu = 2.0
    L = np.array([[[1.0, 0.3], [0.1, 2.0]]])
    s = viscous_stress(L, mu)[0]
    tr = 3.0
    np.testing.assert_allclose(s, [2 * mu * (1 - tr / 3), 2 * mu * (2 - tr / 3), -2 * mu * tr / 3,
                                   2 * mu * 0.2], rtol=1e-14)
    assert s[:3].sum() == pytest.approx(0.0, abs=1e-12)


# --------------------------------------------------------------------------
# Jaumann objectivity


def rigid_rotation(s0, n_steps, update=True, quarter=math.pi / 2):
    omega = 1.3
    t_end = quarter / omega
    dt = t_end / n_steps
    L = np.array([[[0.0, -omega], [omega, 0.0]]])
    s = np.array([s0], dtype=float)
    for _ in range(n_steps):
        if update:
            s = jaumann_update(s, L, dt)
    return s[0]


def in_plane_invariants(s):
    return s[0] + s[1], s[0] * s[1] - s[3] ** 2


def test_jaumann_rotates_stress_with_the_body():
    s0 = np.array([-1e3, -3e3, -2e3, 0.5e3])
    tr0, det0 = in_plane_invariants(s0)
    exact = rotate(s0[None], math.pi / 2)[0]
    # A quarter turn counter-clockwise swaps xx and yy and flips xy.
    np.testing.assert_allclose(exact, [-3e3, -1e3, -2e3, -0.5e3], atol=1e-9)
    Ns = np.array([50, 100, 200, 400])
    drift, miss = [], []
    for n in Ns:
        s = rigid_rotation(s0, int(n))
        tr, det = in_plane_invariants(s)
        assert tr == pytest.approx(tr0, rel=1e-12)  # forward Euler keeps the trace
        assert s[2] == s0[2]
        drift.append(abs(det - det0) / abs(det0))
        miss.append(np.linalg.norm(s - exact) / np.linalg.norm(s0))
    drift, miss = np.array(drift), np.array(miss)
    assert np.all(np.diff(drift) < 0)
    assert -np.polyfit(np.log(Ns), np.log(drift), 1)[0] >= 0.9
    assert -np.polyfit(np.log(Ns), np.log(miss), 1)[0] >= 0.9
    # The axes turned: after 90 degrees xx and yy have swapped within the drift.
    s = rigid_rotation(s0, 400)
    assert abs(s[0] - s0[1]) <= 2 * drift[-1] * np.linalg.norm(s0)
    assert abs(s[1] - s0[0]) <= 2 * drift[-1] * np.linalg.norm(s0)
    assert miss[-1] < 0.02


def test_without_jaumann_terms_axes_do_not_turn():
    s0 = np.array([-1e3, -3e3, -2e3, 0.5e3])
    exact = rotate(s0[None], math.pi / 2)[0]
    frozen = rigid_rotation(s0, 400, update=False)
    np.testing.assert_array_equal(frozen, s0)
    assert np.linalg.norm(frozen - exact) / np.linalg.norm(s0) > 0.5
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(frozen, exact, rtol=0.02, atol=0.02 * np.linalg.norm(s0))


def test_jaumann_sign_matches_exact_small_rotation():
    s0 = np.array([[-1e3, -3e3, -2e3, 0.5e3]])
    omega, dt = 0.7, 1e-6
    L = np.array([[[0.0, -omega], [omega, 0.0]]])
    step = jaumann_update(s0, L, dt) - s0
    exact = rotate(s0, omega * dt) - s0
    np.testing.assert_allclose(step, exact, rtol=1e-5, atol=1e-12)
    # A symmetric gradient (pure stretching) has no spin and changes nothing.
    np.testing.assert_array_equal(jaumann_update(s0, np.array([[[1.0, 2.0], [2.0, -1.0]]]), dt), s0)


# --------------------------------------------------------------------------
# shapes


def test_empty_and_malformed_input():
    mat = sand()
    res = return_map(np.zeros((0, 4)), mat)
    assert res.stress.shape == (0, 4) and res.region.shape == (0,)
    assert consistent_tangent(np.zeros((0, 4)), mat).shape == (0, 4, 4)
    with pytest.raises(ValueError):
        return_map(np.zeros(4), mat)
    with pytest.raises(ValueError):
        viscous_stress(np.zeros((3, 3)), 1.0)

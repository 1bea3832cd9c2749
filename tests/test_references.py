"""The closed forms of DESIGN.md section 7 (references.py) and the discharge figures."""
import math

import numpy as np
import pytest

from hopper_fenicsx.silo import references as ref

RHO, G, R, MU_W, PHI, BETA = 1600.0, 9.81, 0.5, 0.4, 30.0, 30.0


# --- Janssen ----------------------------------------------------------------------------------
@pytest.mark.parametrize("K", [1 / 3, 0.3 / 0.7, 0.5, 0.55])
def test_janssen_deep_fill_limit_is_gamma_R_over_mu_w_for_any_K(K):
    p = ref.janssen_pressure(200.0, RHO, G, R, MU_W, K)
    assert RHO * G * R / MU_W == pytest.approx(19620.0, rel=1e-12)
    assert p == pytest.approx(19620.0, rel=1e-9)


def test_janssen_shallow_depth_is_hydrostatic_K_gamma_z():
    z, K = 1e-4, 0.55
    assert ref.janssen_pressure(z, RHO, G, R, MU_W, K) == pytest.approx(K * RHO * G * z, rel=1e-3)
    assert ref.janssen_pressure(0.0, RHO, G, R, MU_W, K) == 0.0


def test_janssen_vertical_stress_is_p_h_over_K():
    z, K = 2.0, 0.3 / 0.7
    z0 = R / (K * MU_W)
    expected_p_h = RHO * G * R / MU_W * (1 - math.exp(-z / z0))  # 9.74 kPa
    assert ref.janssen_pressure(z, RHO, G, R, MU_W, K) == pytest.approx(expected_p_h, rel=1e-12)
    assert ref.janssen_vertical_stress(z, RHO, G, R, MU_W, K) == pytest.approx(
        expected_p_h / K, rel=1e-12)
    assert expected_p_h == pytest.approx(9736.8, abs=1.0)


def test_lateral_pressure_ratios():
    assert ref.en1991_lateral_pressure_ratio(30.0) == pytest.approx(0.55, abs=1e-12)
    assert ref.en1991_lateral_pressure_ratio(0.0) == pytest.approx(1.1, abs=1e-12)


# --- hopper factors ---------------------------------------------------------------------------
def test_discharge_angle_eps_is_69_8_degrees():
    phi_w = math.degrees(math.atan(MU_W))
    assert phi_w == pytest.approx(21.80, abs=5e-3)
    eps = ref.discharge_hopper_angle(PHI, MU_W)
    assert eps == pytest.approx(69.8, abs=0.05)
    by_hand = phi_w + math.degrees(math.asin(math.sin(math.radians(phi_w)) / 0.5))
    assert eps == pytest.approx(by_hand, abs=1e-9)


def test_discharge_factor_F_e_is_0_889():
    assert ref.discharge_hopper_factor(PHI, MU_W, BETA) == pytest.approx(0.889, abs=1e-3)
    # The closed form written out with the eps of the design note.
    eps = math.radians(ref.discharge_hopper_angle(PHI, MU_W))
    s = math.sin(math.radians(PHI))
    expected = (1 + s * math.cos(eps)) / (1 - s * math.cos(2 * math.radians(BETA) + eps))
    assert ref.discharge_hopper_factor(PHI, MU_W, BETA) == pytest.approx(expected, rel=1e-12)


def test_filling_factor_F_f_formula():
    expected = 1 - 0.2 / (1 + math.tan(math.radians(BETA)) / MU_W)
    assert ref.filling_hopper_factor(MU_W, BETA) == pytest.approx(expected, rel=1e-12)
    assert ref.filling_hopper_factor(MU_W, BETA) == pytest.approx(0.918, abs=1e-3)
    # Steep hopper (beta -> 0): F_f -> 0.8; very shallow (beta -> 90): F_f -> 1.
    assert ref.filling_hopper_factor(MU_W, 1e-6) == pytest.approx(0.8, abs=1e-6)
    assert ref.filling_hopper_factor(MU_W, 89.999) == pytest.approx(1.0, abs=1e-4)


def test_hopper_exponent_n_is_0_50_for_the_plane_hopper_at_discharge():
    F_e = ref.discharge_hopper_factor(PHI, MU_W, BETA)
    n = ref.hopper_exponent(F_e, MU_W, BETA, S=1.0)
    assert n == pytest.approx(0.50, abs=1e-2)
    assert n == pytest.approx(F_e * (1 + MU_W / math.tan(math.radians(BETA))) - 1, rel=1e-12)
    # A cone (S = 2) doubles it.
    assert ref.hopper_exponent(F_e, MU_W, BETA, S=2.0) == pytest.approx(2 * n, rel=1e-12)


@pytest.mark.parametrize("F", [0.889, 0.918])
def test_hopper_wall_pressure_is_F_p_vft_at_the_transition_and_zero_at_the_apex(F):
    h_h, p_vft = 0.866, 22.7e3
    p = ref.hopper_wall_pressure(np.array([0.0, h_h]), h_h, RHO, G, MU_W, BETA, p_vft, F)
    assert p[0] == pytest.approx(0.0, abs=1e-9)
    assert p[1] == pytest.approx(F * p_vft, rel=1e-12)


def test_hopper_wall_pressure_matches_the_slice_balance_in_between():
    h_h, p_vft, F = 0.866, 22.7e3, 0.889
    n = ref.hopper_exponent(F, MU_W, BETA)
    x = 0.4 * h_h
    p_v = RHO * G * h_h / (n - 1) * (0.4 - 0.4 ** n) + p_vft * 0.4 ** n
    assert ref.hopper_wall_pressure(x, h_h, RHO, G, MU_W, BETA, p_vft, F) == pytest.approx(
        F * p_v, rel=1e-12)


# --- the hopper reference helper --------------------------------------------------------------
def test_hopper_apex_height_for_known_geometries():
    # Default bin-hopper: B = 1, b = 0.2, beta = 30: h_h = 0.5 / tan 30 = 0.8660, the hopper
    # itself is 0.4 / tan 30 = 0.6928 high, the apex 0.1732 below the outlet.
    assert ref.hopper_apex_height(1.0, 0.2, 30.0) == pytest.approx(0.8660254, abs=1e-6)
    assert ref.hopper_apex_height(2.0, 0.5, 45.0) == pytest.approx(1.0, abs=1e-12)
    from hopper_fenicsx.mesh.geometry import BinHopper
    geom = BinHopper()
    apex_below_outlet = ref.hopper_apex_height(geom.bin_width, geom.outlet_width,
                                               geom.half_angle) - geom.hopper_height
    assert apex_below_outlet == pytest.approx(0.1 / math.tan(math.radians(30.0)), abs=1e-12)
    with pytest.raises(ValueError):
        ref.hopper_apex_height(1.0, 1.0, 30.0)


def test_hopper_reference_pressures_at_transition_and_outlet():
    B, b, fill = 1.0, 0.2, 2.0
    K = 0.3 / 0.7
    H = 0.5 * (B - b) / math.tan(math.radians(BETA))
    h_h = ref.hopper_apex_height(B, b, BETA)
    y = np.array([0.0, 0.5 * H, H, H + 0.1])
    out = ref.hopper_reference_pressures(y, bin_width=B, outlet_width=b, half_angle=BETA,
                                         fill_height=fill, rho=RHO, g=G, phi=PHI,
                                         mu_w_bin=MU_W, mu_w_hopper=MU_W, K=K)
    assert set(out) == {"filling", "discharge"}
    p_vft = ref.janssen_vertical_stress(fill, RHO, G, B / 2, MU_W, K)
    assert p_vft == pytest.approx(22.72e3, abs=10.0)
    F = {"filling": ref.filling_hopper_factor(MU_W, BETA),
         "discharge": ref.discharge_hopper_factor(PHI, MU_W, BETA)}
    for name, p in out.items():
        assert p[2] == pytest.approx(F[name] * p_vft, rel=1e-12)
        at_outlet = ref.hopper_wall_pressure(h_h - H, h_h, RHO, G, MU_W, BETA, p_vft, F[name])
        assert p[0] == pytest.approx(at_outlet, rel=1e-12)
        assert 0 < p[0] < p[2]
        assert math.isnan(p[3])  # above the transition: not the hopper
    # Ratio hopper pressure just below / Janssen p_h just above the transition is about
    # F_e / K (the "switch" peak, 1.6 to 2 in DESIGN.md for K of 0.43 to 0.55).
    ratio = out["discharge"][2] / ref.janssen_pressure(fill, RHO, G, B / 2, MU_W, K)
    assert ratio == pytest.approx(F["discharge"] / K, rel=1e-12)
    assert 1.6 < ratio < 2.2


# --- the figures ------------------------------------------------------------------------------
def _synthetic_wall_rows(scene, times):
    g = scene.geometry
    rows = []
    for t in times:
        f = scene.loading.gravity_at(t) / scene.loading.gravity
        for side in (-1.0, 1.0):
            for y in np.linspace(g.transition_y, g.top_y, 41):
                p = f * ref.janssen_pressure(g.top_y - y, RHO, G, 0.5, MU_W, 0.43)
                if abs(y - g.transition_y) < 1e-9:
                    p = -1.3e5 * f  # the singular corner
                rows.append(dict(time=t, wall="bin_wall", x=side * g.bin_width / 2, y=y,
                                 s=g.top_y - y, p_n=p))
            for y in np.linspace(0.0, g.transition_y, 21):
                p = f * 2e4 * (0.6 + 0.4 * y / g.transition_y)
                if abs(y - g.transition_y) < 1e-9:
                    p = 2e5 * f
                rows.append(dict(time=t, wall="hopper_wall", x=side * g.half_width_at(y), y=y,
                                 s=0.0, p_n=p))
    return rows


def test_wall_profile_averages_the_two_sides_at_equal_height():
    from hopper_fenicsx.outputs.figures import select_times
    from hopper_fenicsx.silo.wall_measures import wall_profile
    rows = [dict(time=1.0, wall="bin_wall", x=-0.5, y=1.0000000001, p_n=100.0),
            dict(time=1.0, wall="bin_wall", x=0.5, y=1.0, p_n=300.0),
            dict(time=1.0, wall="bin_wall", x=0.5, y=2.0, p_n=50.0)]
    y, p, averaged = wall_profile(rows, "bin_wall", 1.0)
    assert averaged
    np.testing.assert_allclose(y, [1.0, 2.0])
    np.testing.assert_allclose(p, [200.0, 50.0])
    picked = select_times(np.arange(30) * 0.1)
    assert len(picked) == 8 and picked[0] == 0.0 and picked[-1] == pytest.approx(2.9)


def test_plot_discharge_figures_writes_three_pngs(tmp_path):
    from hopper_fenicsx.outputs.figures import plot_discharge_figures
    from hopper_fenicsx.scene.spec import load_scene
    scene = load_scene("fill")
    times = [0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0]  # more than 8: subsampled
    history = [dict(time=t, converged=1, discharge_rate=100 * t, inflow_rate=50.0) for t in times]
    history.insert(3, dict(time=0.7, converged=0, discharge_rate=1e9, inflow_rate=1e9))
    out = tmp_path / "figures"
    paths = plot_discharge_figures(out, _synthetic_wall_rows(scene, times), history, scene)
    assert [p.name for p in paths] == ["fig3_bin_wall.png", "fig4_hopper_wall.png",
                                       "discharge_rate.png"]
    for path in paths:
        assert path.parent == out and path.exists()
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size > 10_000
    # Without the rate columns there is no discharge-rate figure.
    paths = plot_discharge_figures(tmp_path / "no_rates", _synthetic_wall_rows(scene, [1.0]),
                                   [dict(time=1.0, converged=1)], scene)
    assert [p.name for p in paths] == ["fig3_bin_wall.png", "fig4_hopper_wall.png"]


def test_a_3d_run_has_no_section_figures(tmp_path):
    """Figs. 3-4 plot a section's wall against its height y: a 3-D run's rows (y
    horizontal, z up) would draw every ring as a horizontal line, so a 3-D run writes its
    discharge rate only, and says so in --explain's list (planned_figures)."""
    from hopper_fenicsx.outputs.figures import planned_figures, plot_discharge_figures
    from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL
    from hopper_fenicsx.scene.spec import load_scene
    scene = load_scene("discharge_3d")
    walls = [scene.boundary_with_role(role) for role in (BIN_WALL, HOPPER_WALL)]
    rows = [dict(time=0.1, wall=w, x=0.5 * math.cos(a), y=0.5 * math.sin(a), z=z, s=z,
                 p_n=1e3 * z, tau=0.0) for w in walls for a in np.linspace(0, 6, 12)
            for z in (0.5, 1.0, 1.5)]
    history = [dict(time=0.1, converged=1, discharge_rate=1.0, inflow_rate=0.0)]
    paths = plot_discharge_figures(tmp_path, rows, history, scene)
    assert [p.name for p in paths] == ["discharge_rate.png"]
    assert "fig3_bin_wall.png" not in planned_figures(scene, walls, gdim=3)
    assert "fig3_bin_wall.png" in planned_figures(load_scene("discharge"), walls, gdim=2)

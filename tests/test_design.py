"""The design report's EN 1991-4 side (design.py): its factors and curves against the
closed forms they come from, and the report of a round fill against Janssen's ratio."""
import numpy as np
import pytest

from hopper_fenicsx import load_scene
from hopper_fenicsx.silo import design
from hopper_fenicsx.silo import references


@pytest.mark.parametrize("slenderness, C_h", [(3.0, 1.15), (2.0, 1.15), (1.5, 1.075),
                                              (1.0, 1.0), (0.5, 1.0)])
def test_discharge_factor_by_slenderness(slenderness, C_h):
    assert design.discharge_factor(slenderness) == pytest.approx(C_h)


@pytest.mark.parametrize("model, R", [("full", 0.5), ("axisymmetric", 0.25)])
def test_en_bin_pressures_reach_the_deep_fill_limit(model, R):
    """Deep in a tall bin Janssen's pressure tends to gamma A/U / mu_w for any K; EN's
    discharge pressure is C_h times it."""
    scene = load_scene("fill", [f"geometry.model={model}", "geometry.fill_height=40"])
    check = design.DesignCheck(scene, [{"time": 0.0, "wall": "bin_wall", "x": 0.5, "y": 1.0,
                                        "p_n_facet": 0.0, "p_n": 0.0}])
    limit = scene.material.rho * scene.loading.gravity * R / 0.4
    y = np.array([scene.geometry.transition_y])
    assert check.en_bin(y)[0] == pytest.approx(limit, rel=1e-6)
    assert check.en_bin(y, discharge=True)[0] == pytest.approx(1.15 * limit, rel=1e-6)


def test_en_hopper_pressures_are_the_reference_slice_balance():
    """The cone's pressures are references' slice balance with S = 2, K = 1.1 (1 - sin phi)
    and p_vft from the round bin's Janssen (D/4): at the transition F_e p_vft."""
    scene = load_scene("fill", ["geometry.model=axisymmetric"])
    g, m = scene.geometry, scene.material
    check = design.DesignCheck(scene, [{"time": 0.0, "wall": "hopper_wall", "x": 0.1,
                                        "y": 0.1, "p_n_facet": 0.0, "p_n": 0.0}])
    K = references.en1991_lateral_pressure_ratio(m.phi)
    p_vft = references.janssen_vertical_stress(g.fill_height, m.rho, 9.81, g.bin_width / 4,
                                               0.4, K)
    F_e = references.discharge_hopper_factor(m.phi, 0.4, g.half_angle)
    at_top = check.en_hopper(np.array([g.transition_y]), discharge=True)[0]
    assert at_top == pytest.approx(F_e * p_vft, rel=1e-9)


def test_the_corner_is_reported_apart_from_the_switch():
    """A discharge envelope on the hopper wall with a one-element peak at the corner (the
    re-entrant transition) and a broader one below it: the switch pressure is the broader
    one, the corner's peak is reported apart, and neither moves when the corner's grows."""
    scene = load_scene("discharge")
    H = scene.geometry.transition_y
    y = np.linspace(0.0, H, 81)  # stations 0.0087 m apart: the corner share holds four
    shoulder = 50e3 * np.exp(-((y - 0.9 * H) / (0.03 * H)) ** 2)

    def rows(corner):
        out = []
        for t, scale in ((0.0, 0.2), (0.1, 1.0)):
            p = scale * (20e3 + shoulder)
            p[-1] += scale * corner  # the corner facet
            out += [{"time": t, "wall": "hopper_wall", "x": 0.1 + 0.5 * yi / H, "y": yi,
                     "p_n_facet": pi, "p_n": pi} for yi, pi in zip(y, p)]
        return out

    for corner in (100e3, 400e3):
        check = design.DesignCheck(scene, rows(corner))
        computed, en, at = check.switch()
        assert computed == pytest.approx(70e3, rel=1e-3) and at == pytest.approx(0.9 * H)
        peak, peak_y = check.corner()
        assert peak == pytest.approx(20e3 + corner, rel=1e-2) and peak_y == pytest.approx(H)
        assert en > 0

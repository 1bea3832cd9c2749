"""EN 1991-4's eccentric flow channel (silo.eccentric) against the geometry it stands for and
the vertical balance it comes from, and the circumferential reading of a run's wall
stations (silo.eccentric_check) on rows whose answer is known."""
import math

import numpy as np
import pytest

from hopper_fenicsx.silo import eccentric
from hopper_fenicsx.silo.eccentric_check import ANGLE_BINS, ring

CASES = [(G, mu) for G in eccentric.CHANNEL_SHARES for mu in (0.0, 0.25, 0.4)]


@pytest.mark.parametrize("G,mu", CASES)
def test_the_channel_is_the_lens_of_two_circles(G, mu):
    """A_c, U_wc and U_sc against a count of grid points inside both circles and of points
    on each circle inside the other (0.3% with 1200^2 points and 20000 on each circle)."""
    c = eccentric.flow_channel(0.5, G, mu, 30.0)
    assert c.e_c + c.r_c > c.r  # the channel reaches through the wall: it touches an arc
    n = 1200
    x, y = np.meshgrid(np.linspace(-c.r, c.r, n), np.linspace(-c.r, c.r, n))
    inside = (x ** 2 + y ** 2 <= c.r ** 2) & ((x - c.e_c) ** 2 + y ** 2 <= c.r_c ** 2)
    counted = inside.mean() * (2 * c.r) ** 2
    assert c.area == pytest.approx(counted, rel=3e-3)
    t = np.linspace(0, 2 * math.pi, 20000, endpoint=False)
    on_wall = (c.r * np.cos(t) - c.e_c) ** 2 + (c.r * np.sin(t)) ** 2 <= c.r_c ** 2
    assert c.wall_arc == pytest.approx(on_wall.mean() * 2 * math.pi * c.r, rel=3e-3)
    on_channel = (c.e_c + c.r_c * np.cos(t)) ** 2 + (c.r_c * np.sin(t)) ** 2 <= c.r ** 2
    assert c.solid_arc == pytest.approx(on_channel.mean() * 2 * math.pi * c.r_c, rel=3e-3)


def test_wall_friction_pulls_the_channel_off_the_wall():
    """eta = mu_w / tan(phi) = 1 puts the channel tangent to the wall (no arc); a rougher
    wall's channel touches less of it than a smoother one's."""
    tangent = eccentric.flow_channel(0.5, 0.4, math.tan(math.radians(30.0)), 30.0)
    assert tangent.e_c + tangent.r_c == pytest.approx(tangent.r)
    assert tangent.theta_c == pytest.approx(0.0, abs=1e-6)
    arcs = [eccentric.flow_channel(0.5, 0.4, mu, 30.0).theta_c for mu in (0.0, 0.2, 0.4)]
    assert arcs[0] > arcs[1] > arcs[2] > 0


@pytest.mark.parametrize("G", eccentric.CHANNEL_SHARES)
def test_the_channel_pressure_balances_a_slice_of_the_channel(G):
    """d(A_c p_v)/dz = gamma A_c - (mu_w U_wc + tan(phi) U_sc) p_h with p_v = p_h / K, to
    the finite difference's error; p_hce below p_hf under the surface, where both are zero,
    and p_hae what makes their mean p_hf."""
    mu, phi, K, rho, g = 0.4, 30.0, 0.55, 1600.0, 9.81
    c = eccentric.flow_channel(0.5, G, mu, phi)
    z = np.linspace(0.0, 3.0, 30001)
    p = eccentric.channel_pressures(z, c, rho, g, mu, phi, K)
    p_h = p["p_hce"]
    lhs = np.gradient(c.area * p_h / K, z)
    rhs = rho * g * c.area - (mu * c.wall_arc + math.tan(math.radians(phi)) * c.solid_arc) * p_h
    assert np.abs(lhs - rhs)[1:-1].max() < 1e-5 * rho * g * c.area
    assert p_h[0] == 0 and np.all(p_h[1:] < p["p_hf"][1:])
    assert np.allclose(p["p_hae"] + p_h, 2 * p["p_hf"])


def _rows(speed, pressure, z=1.0):
    """Wall stations on a ring at height z, four per angle bin, with the given functions
    of the angle (degrees in [0, 360), as the stations carry it)."""
    theta = (np.arange(4 * ANGLE_BINS) + 0.5) * 360.0 / (4 * ANGLE_BINS)
    return [{"wall": "w", "time": 0.1, "z": z, "theta": t, "v_t": speed(t),
             "p_n_facet": pressure(t)} for t in theta]


def test_the_channel_arc_is_read_across_the_seam():
    """A sliding speed that is high within 40 degrees of theta = 0 (where the angles wrap
    from 360 to 0) and low elsewhere gives the arc -45 to 45 on 15-degree bins, and the
    pressures on it, beside it and elsewhere."""
    def fast(t):
        return 1.0 if min(t, 360.0 - t) < 40.0 else 0.1

    def pressure(t):
        a = min(t, 360.0 - t)
        return 10.0 if a < 40.0 else (30.0 if a < 80.0 else 20.0)
    rows = _rows(fast, pressure) + _rows(lambda t: 5.0, lambda t: 99.0, z=2.0)
    r = ring(rows, "w", 0.1, 1.0, 0.2, depth=1.0)
    low, high = r.channel_arc()
    assert (low, high) == (-45.0, 45.0)
    assert r.mean_within(low, high) == pytest.approx((4 * 10.0 + 2 * 15.0) / 6)  # the edge bins hold a 30
    assert r.largest_beside(low, high) == 30.0
    whole = ring(rows, "w", 0.1, 2.0, 0.2, depth=0.0)
    assert whole.channel_arc() == (-180.0, 180.0)


def test_a_discharge_that_starts_at_t_0_reports_both_states():
    """A discharge run's first output time is t = 0 (the filled state): the check reads it as
    the filling state, and the report carries the filling and the discharge tables."""
    from hopper_fenicsx.scene.geometry import BIN_WALL
    from hopper_fenicsx.scene.spec import load_scene
    from hopper_fenicsx.silo.eccentric_check import DEPTHS, EccentricCheck
    scene = load_scene("discharge_3d", ["geometry.outlet_offset=0.25"])
    g, wall = scene.geometry, scene.boundary_with_role(BIN_WALL)
    rows = []
    for t, speed in ((0.0, lambda a: 0.0), (0.3, lambda a: 1.0 if min(a, 360 - a) < 40 else 0.1)):
        for share in DEPTHS:
            rows += [dict(r, wall=wall, time=t) for r in
                     _rows(speed, lambda a: 1e3, z=g.top_z - share * g.fill_height)]
    check = EccentricCheck(scene, rows)
    assert check.times == (0.0, 0.3) and check.discharges
    text = check.markdown()
    assert "| filling state | t = 0 s |" in text and "| discharge state | t = 0.3 s |" in text
    assert text.count("| 90 (-45 to 45) |") == len(DEPTHS)


@pytest.mark.parallel
def test_a_plane_offset_fill_stands_on_janssen_on_both_bin_walls(shared_dir, comm):
    """The plane counterpart: a fill over an outlet under the right bin wall (its hopper wall
    vertical, the left one at 49 degrees). Far above the hopper both bin walls carry
    Janssen's pressure (4 m of fill, depths 1-3 m: 6%, the concentric fill's own error is
    4%), and the sheared section's weight stands on the walls (vertical balance)."""
    from hopper_fenicsx import load_scene, run_scene
    from hopper_fenicsx.outputs.io import read_csv
    from hopper_fenicsx.scene.geometry import BIN_WALL
    from hopper_fenicsx.silo.references import janssen_pressure
    scene = load_scene("fill", ["geometry.fill_height=4.0", "geometry.mesh_size=0.08",
                                "geometry.outlet_offset=0.4"])
    g, m, wall = scene.geometry, scene.material, scene.boundary_with_role(BIN_WALL)
    assert g.wall_angles[1] == pytest.approx(0.0, abs=1e-9)
    result = run_scene(scene, shared_dir / "offset_fill", comm, quiet=True)
    assert result.summary["equilibrium_error"] < 5e-3
    assert result.summary["weight"] == pytest.approx(m.rho * 9.81 * g.area, rel=1e-10)
    rows = [r for r in read_csv(result.directory / "wall_pressure.csv")
            if r["wall"] == wall and abs(r["time"] - scene.time.t_end) < 1e-9]
    for side in (-1.0, 1.0):
        y, p = (np.array([r[k] for r in rows if r["x"] * side > 0]) for k in ("y", "p_n"))
        depth = g.top_y - y
        band = (depth >= 0.25 * g.fill_height - 1e-9) & (depth <= 0.75 * g.fill_height + 1e-9)
        assert band.sum() >= 40
        janssen = janssen_pressure(depth[band], m.rho, 9.81, g.hydraulic_radius,
                                   scene.boundaries[wall].mu_w, m.lateral_pressure_ratio)
        error = np.abs(p[band] - janssen) / janssen
        assert error.max() < 0.06, f"side {side:+.0f}: worst {error.max():.3f}"

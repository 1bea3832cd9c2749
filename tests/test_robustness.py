"""Scenes nobody tuned the solver for, every one with the default solver settings (no
solver override anywhere in this file), each checked against physics, not only completion.

- the fill on three meshes, the finest four times the default's cells, and the first steps
  of the discharge on each (the discharge starts from that fill);
- a block on an incline: held by friction below the friction angle (stays at rest, carries
  its weight), sliding above it with inertia for more than 20 of its own lengths
  (acceleration g (sin a - mu cos a), the wall's normal force W cos a, friction mu_w p_n);
- a cohesive Mohr-Coulomb block squeezed to collapse between frictionless plates, one of them
  moving (psi = 0 and psi = phi): the plane-strain unconfined strength 2 c cos(phi) /
  (1 - sin phi) exactly;
- a surcharge on the fill, applied at once and ramped (an expression in t), against Janssen
  with a surcharge;
- the discharge with 2.5, 5 and 10 times the default step;
- the fill with P1 velocities;
- a rigid strip footing on a weightless c-phi layer: Prandtl's limit load c N_c, approached
  from above at first order with psi = phi, far lower with psi = 0.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.outputs.io import read_csv
from hopper_fenicsx.silo.references import janssen_pressure

SCENES = Path(__file__).resolve().parent / "scenes"
QUIET = ["output.xdmf=false", "output.figures=false"]


def run(shared_dir, comm, scene_name, overrides, tag):
    scene = load_scene(str(scene_name), QUIET + overrides)
    result = run_scene(scene, shared_dir / tag, comm, quiet=True)
    return scene, result


def wall_rows(result, wall, t):
    rows = [r for r in read_csv(result.directory / "wall_pressure.csv")
            if r["wall"] == wall and abs(r["time"] - t) < 1e-9]
    return {k: np.array([r[k] for r in rows]) for k in rows[0]} if rows else {}


def reactions(result, t):
    return {r["boundary"]: r for r in read_csv(result.directory / "reactions.csv")
            if abs(r["time"] - t) < 1e-9}


def janssen_band_error(scene, stations, surcharge=0.0):
    """Largest relative distance of the bin wall's facet-mean pressure from Janssen over
    25-75% of the fill depth (K = nu / (1 - nu), confined elastic filling)."""
    geometry, material = scene.geometry, scene.material
    depth = geometry.top_y - stations["y"]
    band = (depth >= 0.25 * geometry.fill_height) & (depth <= 0.75 * geometry.fill_height)
    assert band.sum() >= 10
    janssen = janssen_pressure(depth[band], material.rho, scene.loading.gravity,
                               geometry.bin_width / 2, scene.boundaries["bin_wall"].mu_w,
                               material.lateral_pressure_ratio, surcharge)
    return float(np.max(np.abs(stations["p_n_facet"][band] - janssen) / janssen))


@pytest.mark.parametrize("mesh_size, steps", [(0.05, 5), (0.035, 4), (0.025, 3)])
def test_fill_and_first_discharge_steps_on_finer_meshes(shared_dir, comm, mesh_size, steps):
    """The fill's first step starts at the stress-free apex of the cohesionless cone, the
    hardest step of the scene; the chord iteration failed it on the two finer meshes."""
    scene, result = run(shared_dir, comm, "discharge",
                        [f"geometry.mesh_size={mesh_size}", f"time.t_end={0.002 * steps}",
                         "output.times=[]"], f"fine-{mesh_size}")
    filled = wall_rows(result, "bin_wall", 0.0)
    assert janssen_band_error(scene, filled) < 0.10
    history = [h for h in read_csv(result.directory / "history.csv") if h["converged"] == 1]
    assert history[-1]["time"] == pytest.approx(0.002 * steps)
    # At the scene's dt, or with (at most) one step halved: the gate opening's second step
    # creeps at 0.025 (45 iterations at dt on 2 ranks, which a creep test of 30 iterations
    # stopped; the default's 50 lets it converge). How long it creeps varies from run to
    # run on 2 ranks: MUMPS's parallel factorisation schedules its fronts at run time, and
    # the gate opening's first iteration amplifies its rounding (4.07e2 to 4.26e2 after
    # one iteration, four runs).
    assert result.summary["retries"] <= 1
    rates = [h["discharge_rate"] for h in history]
    assert 0 < rates[0] < rates[-1]  # the gate is open and the flow accelerates
    # The gate opening is the discharge's hard part (measured: 5.6, 8.8 and 17 iterations
    # a step over these first steps).
    assert result.summary["mean_iterations_per_step"] <= 25


@pytest.mark.parametrize("stick", [None, 1.0])
def test_block_on_incline_below_friction_angle_stays_at_rest(shared_dir, comm, stick):
    """Held by its friction with the default stick stiffness and with one a hundred times
    softer (solver.stick_penalty = 1): the stick's elastic slip, mu_w p_n h / (k E), is
    bounded, and the block comes to rest in either."""
    overrides = [] if stick is None else [f"solver.stick_penalty={stick}"]
    scene, result = run(shared_dir, comm, SCENES / "inclined_rest.toml", overrides,
                        f"incline-rest-{stick}")
    angle = math.radians(35.0)
    weight = result.summary["weight"]
    wall = reactions(result, scene.time.t_end)["wall"]
    # The wall carries the whole weight: W cos a across it, W sin a along it (held up).
    assert wall["F_normal"] == pytest.approx(weight * math.cos(angle), rel=1e-6)
    assert wall["F_tangential"] == pytest.approx(weight * math.sin(angle), rel=1e-6)
    stations = wall_rows(result, "wall", scene.time.t_end)
    # mu_w = 0.8 > tan 35 = 0.70: held. The friction is fully mobilised at few nodes if
    # any (an end of the block, where the pressure drops), and nothing moves.
    assert stations["slip"].mean() < 0.25
    assert wall["F_tangential"] < 0.9 * scene.boundaries["wall"].mu_w * wall["F_normal"]
    assert np.max(np.abs(stations["v_t"])) < 1e-12  # at rest once gravity holds


def test_block_slides_down_incline_above_friction_angle(shared_dir, comm):
    """mu_w = 0.4 < tan 35: 1.9 s of sliding with inertia, 21.8 block lengths. The stress
    history is Eulerian: the block's material streams through the fixed mesh."""
    scene, result = run(shared_dir, comm, SCENES / "inclined_slide.toml", [], "incline-slide")
    angle, mu_w, g = math.radians(35.0), 0.4, scene.loading.gravity
    acceleration = g * (math.sin(angle) - mu_w * math.cos(angle))
    t_end = scene.time.t_end
    assert 0.5 * acceleration * t_end ** 2 > 20 * 0.2  # slid more than 20 lengths (0.2 m)
    weight = result.summary["weight"]
    for t in (1.0, t_end):
        stations = wall_rows(result, "wall", t)
        assert stations["slip"].all()
        # Down the wall (the tangent points up it), at the closed-form speed.
        assert np.mean(stations["v_t"]) == pytest.approx(-acceleration * t, rel=1e-3)
        wall = reactions(result, t)["wall"]
        assert wall["F_normal"] == pytest.approx(weight * math.cos(angle), rel=2e-3)
        assert wall["F_tangential"] == pytest.approx(mu_w * wall["F_normal"], rel=1e-6)
        assert np.allclose(stations["tau"], mu_w * stations["p_n"], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("psi", [0.0, 30.0])
def test_cohesive_block_squeezed_to_collapse(shared_dir, comm, psi):
    scene, result = run(shared_dir, comm, SCENES / "block_compression.toml",
                        [f"material.psi={psi}"], f"collapse-{psi}")
    material = scene.material
    phi = math.radians(material.phi)
    strength = 2 * material.c * math.cos(phi) / (1 - math.sin(phi))  # 34.64 kPa
    width = 0.5
    # Elastic: the plane-strain modulus E / (1 - nu^2), within the walls' penalty
    # compliance (2 h / (penalty H) = 0.2% here).
    strain = 3e-3 * 0.1 / 1.0
    elastic = reactions(result, 0.1)["top"]["F_normal"]
    assert elastic == pytest.approx(material.E / (1 - material.nu ** 2) * strain * width,
                                    rel=5e-3)
    # Collapsed: the plate's force stays at the strength while the block flows. With
    # psi < phi the step viscosity relaxes the change of mechanism at collapse (about
    # 0.21 s) over a few steps: 3.2e-3 above the strength at 0.3 s, 1e-5 at 0.5 s, 0 at 1 s.
    for t, tolerance in ((0.3, 5e-3), (0.5, 3e-5), (scene.time.t_end, 1e-6)):
        top = reactions(result, t)["top"]
        assert top["F_normal"] == pytest.approx(strength * width, rel=tolerance)
    assert result.summary["retries"] == 0


@pytest.mark.parametrize("pressure", ["1e4", '"1e4 * min(t, 1)"'])
def test_surcharge_applied_at_once_or_ramped(shared_dir, comm, pressure):
    scene, result = run(shared_dir, comm, "fill", [f"boundaries.top.pressure={pressure}"],
                        f"surcharge-{len(pressure)}")
    stations = wall_rows(result, "bin_wall", scene.time.t_end)
    assert janssen_band_error(scene, stations, surcharge=1e4) < 0.10
    assert result.summary["equilibrium_error"] < 1e-6  # the surcharge's force included
    assert "traction:top" in result.summary["terms"]


# Measured on 618dba0 (the frozen-Jacobian GMRES default) over the same window, the gate
# opening (t <= 0.04 s): 21.3 iterations a step and no retry at dt = 0.005, 25.4 and 2
# retries at 0.01, 25.4 and 3 retries at 0.02 (step 1 failed and was halved); 30, 133 and
# 197 s on one core. With the dynamic step viscosity (the viscosity topped up to
# 1e-2 E dt) this code took 11.6, 14.0 and 20.5 iterations a step and no retry (without
# it 13.5 and 1 retry, 51 and none, 51 and 1: the rate-independent step is close to
# ill-posed there), but 25.5 at dt = 0.02 on Debian 13; with the critical-point line
# search that "auto" picks for such steps, 6.9, 8.0 and 10.0 (6.8, 8.3, 10.5 on Debian
# 13). So this asserts fewer of both, and the physics of the opening.
@pytest.mark.parametrize("dt, before", [(0.005, 21.3), (0.01, 25.4), (0.02, 25.4)])
def test_discharge_with_larger_steps(shared_dir, comm, dt, before):
    scene, result = run(shared_dir, comm, "discharge",
                        [f"time.dt={dt}", "time.t_end=0.04", "output.times=[]"], f"dt-{dt}")
    summary = result.summary
    assert "step_viscosity" in summary["terms"]
    assert summary["mean_iterations_per_step"] < before
    assert summary["retries"] == 0
    history = [h for h in read_csv(result.directory / "history.csv") if h["converged"] == 1]
    assert history[-1]["discharge_rate"] > 0
    # The outlet's load falls as the gate opens (the lowest 20% of the hopper wall).
    start, end = (wall_rows(result, "hopper_wall", t) for t in (0.0, 0.04))
    low = start["y"] < 0.2 * start["y"].max()
    assert end["p_n_facet"][low].mean() < 0.9 * start["p_n_facet"][low].mean()


def test_discharge_with_p1_velocities(shared_dir, comm):
    """The preceding fill runs on the discharge's own spaces (it once kept P2 and the state
    did not fit): the P1 fill at t = 0 is Janssen's, and the gate opens."""
    scene, result = run(shared_dir, comm, "discharge",
                        ["solver.degree=1", "time.t_end=0.01", "output.times=[]"], "p1-discharge")
    assert janssen_band_error(scene, wall_rows(result, "bin_wall", 0.0)) < 0.10
    history = [h for h in read_csv(result.directory / "history.csv") if h["converged"] == 1]
    assert 0 < history[0]["discharge_rate"] < history[-1]["discharge_rate"]


def test_fill_with_p1_velocities(shared_dir, comm):
    scene, result = run(shared_dir, comm, "fill", ["solver.degree=1"], "fill-p1")
    stations = wall_rows(result, "bin_wall", scene.time.t_end)
    assert janssen_band_error(scene, stations) < 0.10
    assert result.summary["equilibrium_error"] < 1e-6


def prandtl_bearing_factor(phi_degrees):
    """Prandtl's N_c = (exp(pi tan phi) tan^2(45 deg + phi / 2) - 1) cot phi."""
    phi = math.radians(phi_degrees)
    n_q = math.exp(math.pi * math.tan(phi)) * math.tan(math.pi / 4 + phi / 2) ** 2
    return (n_q - 1) / math.tan(phi)


def test_strip_footing_reaches_prandtls_limit_load(shared_dir, comm):
    """A smooth rigid strip footing pressed into a weightless c-phi layer. With associated
    flow the load plateaus at Prandtl's q = c N_c (30.14 at phi = 30 deg), approached from
    above at first order as the mesh is refined: +9.7% and +7.0% at h = 0.25 and 0.18
    (order 0.99; benchmarks/footing_limit_load.py on graded meshes: +3.9%, +2.8% at 0.1,
    0.07). With psi = 0 the load is far lower at the same settlement and has no plateau
    (docs/perturbation-growth.md, the quasi-static scene)."""
    errors, loads = [], {}
    for psi, size in ((30.0, 0.25), (30.0, 0.18), (0.0, 0.25)):
        scene, result = run(shared_dir, comm, SCENES / "strip_footing.toml",
                            [f"material.psi={psi}", f"mesh.size={size}"], f"footing-{psi}-{size}")
        q = {t: reactions(result, t)["footing"]["F_normal"] / 0.5 / scene.material.c
             for t in (2.0, 3.0, 4.0)}
        loads[psi, size] = q
        if psi > 0:
            assert q[4.0] == pytest.approx(q[3.0], rel=3e-3)  # on the plateau
            errors.append(q[4.0] / prandtl_bearing_factor(scene.material.phi) - 1)
    assert 0 < errors[1] < errors[0] < 0.11
    order = math.log(errors[0] / errors[1]) / math.log(0.25 / 0.18)
    assert 0.6 < order < 1.5
    for t in (2.0, 3.0, 4.0):
        assert loads[0.0, 0.25][t] < 0.8 * loads[30.0, 0.25][t]

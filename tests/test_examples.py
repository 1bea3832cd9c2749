"""The examples/ gallery: each scene a user copies from runs on a coarse mesh (0.1 m) for
a short time (`--set` overrides) and shows what its comments say it shows."""
from pathlib import Path

import numpy as np
import pytest

from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.outputs.io import read_csv
from hopper_fenicsx.silo.references import janssen_pressure
from hopper_fenicsx.silo.wall_measures import wall_profile

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
QUICK = ["output.xdmf=false", "output.figures=false"]
DISCHARGE = ["time.t_end=0.02", "output.times=[0.01, 0.02]", *QUICK]  # 10 steps
FILL = ["time.dt=0.25", *QUICK]  # gravity ramped over 4 steps


def run(name, overrides, directory, comm):
    scene = load_scene(str(EXAMPLES / f"{name}.toml"), overrides)
    result = run_scene(scene, directory / name, comm, quiet=True)
    history = [h for h in read_csv(result.directory / "history.csv") if h["converged"] == 1]
    return scene, result, history


def beverloo_scale(scene) -> float:
    """rho b sqrt(g b): the scale of a slot's discharge rate (kg/s per metre depth)."""
    b, g = scene.geometry.outlet_width, scene.loading.gravity
    return scene.material.rho * b * np.sqrt(g * b)


def test_every_example_is_tested():
    tested = {"paper_silo", "paper_silo_polygon", "paper_silo_polygon_fill", "round_silo",
              "flat_bottomed_bin", "cohesive_arch", "surcharged_wedge", "own_polygon"}
    assert {p.stem for p in EXAMPLES.glob("*.toml")} == tested  # the polygon: test_roles.py
    for path in EXAMPLES.glob("*.toml"):
        assert path.read_text().startswith("# "), f"{path.name}: no comment on what it shows"


def test_paper_silo_is_the_builtin_discharge_and_flows(tmp_path, comm):
    scene = load_scene(str(EXAMPLES / "paper_silo.toml"))
    builtin = load_scene("discharge")
    assert scene.replace(name=builtin.name, base_dir=builtin.base_dir) == builtin
    scene, result, history = run("paper_silo", ["geometry.mesh_size=0.1", *DISCHARGE],
                                 tmp_path, comm)
    rates = [h["discharge_rate"] for h in history]
    assert 0 < rates[0] < rates[-1]  # the gate open, the flow speeding up
    assert result.summary["equilibrium_error"] < 1e-6
    assert (result.directory / "report.md").is_file()


def test_round_silo_flows_and_reports_round_forms(tmp_path, comm):
    scene, result, history = run("round_silo", ["geometry.mesh_size=0.1", *DISCHARGE],
                                 tmp_path, comm)
    assert scene.geometry.axisymmetric
    assert all(h["discharge_rate"] > 0 for h in history)
    assert result.summary["equilibrium_error"] < 1e-6
    assert "round silo" in (result.directory / "report.md").read_text()


def test_flat_bottomed_bin_balances_and_its_walls_carry_janssen(tmp_path, comm):
    scene, result, _ = run("flat_bottomed_bin", ["mesh.size=0.1", *FILL], tmp_path, comm)
    assert result.summary["equilibrium_error"] < 1e-4
    assert scene.boundary_with_role("top") == "top"  # by its name
    assert scene.boundary_with_role("hopper_wall") is None
    assert not (result.directory / "report.md").exists()  # no hopper: no design report
    y, p, _ = wall_profile(result.wall_rows, "wall", scene.time.t_end)
    top, m = 2.0, scene.material
    band = (top - y >= 0.5) & (top - y <= 1.5)
    janssen = janssen_pressure(top - y[band], m.rho, scene.loading.gravity, 0.5, 0.4,
                               m.lateral_pressure_ratio)
    np.testing.assert_allclose(p[band], janssen, rtol=0.1)


def test_cohesive_arch_holds_over_the_narrow_outlet(tmp_path, comm):
    scene, result, history = run("cohesive_arch", ["geometry.mesh_size=0.1", *DISCHARGE],
                                 tmp_path, comm)
    assert scene.material.c > 0 and scene.geometry.outlet_width < 0.2
    rates = np.array([h["discharge_rate"] for h in history])
    assert np.all(np.isfinite(rates))
    # The cohesionless paper silo reaches 6% of its own scale by t = 0.02 s.
    assert abs(rates[-1]) < 1e-3 * beverloo_scale(scene)


def test_surcharged_wedge_carries_janssen_with_its_top_load(tmp_path, comm):
    scene, result, _ = run("surcharged_wedge", ["geometry.mesh_size=0.1", *FILL],
                           tmp_path, comm)
    assert result.summary["equilibrium_error"] < 1e-4
    g, m, q = scene.geometry, scene.material, 2e4
    y, p, _ = wall_profile(result.wall_rows, "bin_wall", scene.time.t_end)
    K = m.lateral_pressure_ratio
    depth = g.top_y - y
    band = (depth >= 0.3) & (depth <= 1.5)  # below the top corner, above the transition
    with_load = janssen_pressure(depth[band], m.rho, scene.loading.gravity,
                                 g.hydraulic_radius, 0.4, K, surcharge=q)
    np.testing.assert_allclose(p[band], with_load, rtol=0.05)
    # The load's share K q exp(-z / z0) is no small correction there: without it the wall
    # pressure would be a quarter lower at the band's top.
    without = janssen_pressure(depth[band], m.rho, scene.loading.gravity,
                               g.hydraulic_radius, 0.4, K)
    assert np.max(p[band] / without) > 1.25


def test_own_polygon_discharges_through_its_spout_by_role(tmp_path, comm):
    scene, result, history = run("own_polygon",
                                 ["mesh.size=0.1", *DISCHARGE, "output.figures=true"],
                                 tmp_path, comm)
    assert scene.roles() == {"bin_wall": "wall", "hopper_wall": "chute", "outlet": "spout",
                             "top": "lid"}
    assert scene.silo_geometry() is None  # eccentric: no EN 1991-4 design report
    assert not (result.directory / "report.md").exists()
    assert history[-1]["discharge_rate"] > 0
    assert result.summary["equilibrium_error"] < 1e-6
    for figure in ("fig3_bin_wall.png", "fig4_hopper_wall.png", "discharge_rate.png"):
        assert (result.directory / "figures" / figure).is_file()


@pytest.mark.parametrize("name", ["paper_silo_polygon", "paper_silo_polygon_fill"])
def test_the_polygon_silo_reads_as_the_paper_s(name):
    scene = load_scene(str(EXAMPLES / f"{name}.toml"))
    assert scene.silo_geometry() == load_scene("discharge").geometry

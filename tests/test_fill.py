"""The filled bin at rest, against closed forms: equilibrium, Janssen, Coulomb, v.n = 0,
and no creep under constant gravity. One run (fill, then hold as long again) serves all."""
import dolfinx.fem
import numpy as np
import pytest
import ufl

from conftest import SOLVER_ATOL, station_pressures
from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.platform import compat
from hopper_fenicsx.outputs.io import read_csv
from hopper_fenicsx.silo.references import janssen_pressure

pytestmark = pytest.mark.parallel

FILL_END, HOLD_END = 1.0, 2.0


@pytest.fixture(scope="module")
def filled(shared_dir, comm):
    scene = load_scene("fill", [f"time.t_end={HOLD_END}", f"output.times=[{FILL_END}]"])
    result = run_scene(scene, shared_dir / "fill", comm, quiet=True)
    rows = read_csv(result.directory / "wall_pressure.csv")
    return scene, result, rows


def test_the_folder_holds_what_explain_lists(filled):
    """--explain's outputs (run_folder.files) are what the run left, file by file: the fill
    is quasi-static (no Figs. 3-4) with a design report."""
    from hopper_fenicsx.outputs.run_folder import files
    _, result, _ = filled
    listed = dict(files(result.problem))
    made = {p.name for p in result.directory.iterdir() if not p.name.startswith(".")}
    assert made == {name.rstrip("/") for name in listed} | {"fields"}
    figures = {p.name for p in (result.directory / "figures").iterdir()}
    assert figures == set(listed["figures/"].split(", "))


def stations(rows, wall, t):
    sel = [r for r in rows if r["wall"] == wall and abs(r["time"] - t) < 1e-9]
    return {k: np.array([r[k] for r in sel]) for k in ("x", "y", "s", "p_n", "tau", "v_n",
                                                       "v_t", "slip")}


def test_output_contract(filled):
    _, result, rows = filled
    out = result.directory
    for name in ("scene.toml", "fields.xdmf", "fields/fields.h5", "wall_pressure.csv", "history.csv",
                 "summary.json", "figures/wall_pressure.png"):
        assert (out / name).exists(), name
    assert list(rows[0])[:7] == ["time", "wall", "x", "y", "s", "p_n", "tau"]
    history = read_csv(out / "history.csv")
    assert [h["step"] for h in history] == list(range(1, 21))
    assert all(h["converged"] == 1 for h in history)
    for key in ("dofs", "ranks", "runtime_s", "steps", "iterations", "jacobian_assemblies",
                "weight", "reaction_vertical", "equilibrium_error", "dolfinx_version"):
        assert key in result.summary


def test_solver_bookkeeping(filled):
    """The default, modified Newton: one PETSc-counted factorisation per assembly, the
    matrix kept across iterations and steps (fewer assemblies than iterations), and a fresh
    one at every iteration of the first step's continuation."""
    _, result, _ = filled
    history = read_csv(result.directory / "history.csv")
    assert result.summary["jacobian_mode"] == "refresh"
    # The first step starts from rest on unloaded walls: it goes by continuation, with one
    # more assembly for the friction's elastic predictor (step.StepSolver).
    assert history[0]["continuation"] == 1 and history[0]["iterations"] > 5
    assert history[0]["jacobian_assemblies"] == history[0]["iterations"] + 1
    for h in history:
        assert h["factorisations"] == h["jacobian_assemblies"]
        if h is not history[0]:
            assert h["jacobian_assemblies"] <= h["iterations"]
    summary = result.summary
    assert summary["jacobian_assemblies"] < summary["iterations"]


def test_yielded_zone_is_written_and_lies_at_the_walls(filled, comm):
    """The fill yields along the walls and the hopper, not in the bin's core: where it
    flowed plastically (equivalent plastic strain > 0). Not the current `yielded` flag:
    while gravity holds, the step viscosity lets part of those points unload a little
    (measured: 44% of the near-wall points on the yield surface at the end of filling;
    after holding for 1 s, 12% within 1e-6 of it and 40% within 1e-3)."""
    _, result, _ = filled
    problem = result.problem
    plastic = problem.material.plastic_strain
    X = ufl.SpatialCoordinate(problem.mesh)
    # The scalar and the 4-value quadrature spaces number their points alike.
    x = compat.quadrature_values(
        dolfinx.fem.Expression(ufl.as_vector([X[0], X[1], 0.0, 0.0]),
                               compat.quadrature_points(problem.mesh, 2)), problem.ctx.Q)
    flags = (plastic.x.array > 0).astype(float)
    geometry = problem.scene.geometry
    core = (np.abs(x[:, 0]) < 0.2) & (x[:, 1] > geometry.transition_y + 0.5) \
        & (x[:, 1] < geometry.top_y - 0.5)
    near_wall = (np.abs(x[:, 0]) > 0.45) & (x[:, 1] > geometry.transition_y + 0.2)
    fraction = lambda mask: (comm.allreduce(float(flags[mask].sum())) /  # noqa: E731
                             max(1, comm.allreduce(int(mask.sum()))))
    assert fraction(core) < 0.05
    assert fraction(near_wall) > max(0.3, 5 * fraction(core))  # measured 0.44
    text = (result.directory / "fields.xdmf").read_text()
    assert 'Name="yielded"' in text and 'Name="equivalent_plastic_strain"' in text


def test_frozen_jacobian_reaches_the_same_wall_pressures(filled, shared_dir, comm):
    """The paper's quasi-Newton (the chord iteration of eq. 28, still selectable): one
    assembly and one factorisation per step that iterates, at its start, and the same wall
    pressures as Newton to the nonlinear tolerance: the default's (solver.atol of the weight,
    against 1e-11 here) leaves them 9.6 atol of the largest apart (measured at atol 1e-5;
    under 10 at 1e-6): bound 20 atol."""
    _, result, rows = filled
    scene = load_scene("fill", [f"time.t_end={FILL_END}", "output.times=[]",
                                "solver.jacobian=frozen", "solver.linear=direct",
                                "solver.line_search=l2", "solver.max_iterations=400",
                                "solver.rtol=1e-10", "solver.atol=1e-11"])
    frozen = run_scene(scene, shared_dir / "fill-frozen", comm, quiet=True)
    history = read_csv(frozen.directory / "history.csv")
    for h in history[1:]:  # the first goes by continuation, assembling every iteration
        assert h["jacobian_assemblies"] == h["factorisations"] == (1 if h["iterations"] else 0)
    others = read_csv(frozen.directory / "wall_pressure.csv")
    for wall in ("bin_wall", "hopper_wall"):
        (xa, pa), (xb, pb) = (station_pressures(t, wall, FILL_END) for t in (rows, others))
        assert xa == xb
        assert np.max(np.abs(pa - pb)) < 20 * SOLVER_ATOL * np.max(np.abs(pa))


def test_global_equilibrium(filled):
    _, result, _ = filled
    assert result.summary["equilibrium_error"] < 5e-3
    expected_weight = 1600 * 9.81 * load_scene("fill").geometry.area
    assert result.summary["weight"] == pytest.approx(expected_weight, rel=1e-10)


def test_janssen_on_bin_wall(filled):
    scene, _, rows = filled
    geometry, material = scene.geometry, scene.material
    wall = stations(rows, "bin_wall", FILL_END)
    depth = geometry.top_y - wall["y"]
    band = (depth >= 0.25 * geometry.fill_height - 1e-9) & (depth <= 0.75 * geometry.fill_height + 1e-9)
    assert band.sum() >= 20
    janssen = janssen_pressure(depth[band], material.rho, scene.loading.gravity,
                               geometry.hydraulic_radius, scene.boundaries["bin_wall"].mu_w,
                               material.lateral_pressure_ratio)
    error = np.abs(wall["p_n"][band] - janssen) / janssen
    assert error.max() < 0.10, f"worst {error.max():.3f}"


@pytest.mark.parametrize("wall_name", ["bin_wall", "hopper_wall"])
def test_coulomb_friction_law(filled, wall_name):
    scene, _, rows = filled
    mu_w = scene.boundaries[wall_name].mu_w
    for t in (FILL_END, HOLD_END):
        wall = stations(rows, wall_name, t)
        limit = mu_w * np.maximum(wall["p_n"], 0.0)
        assert np.all(np.abs(wall["tau"]) <= limit * (1 + 1e-3) + 1e-9)
    # At the end of filling the fill settles along the walls: where it slips, friction is full.
    wall = stations(rows, wall_name, FILL_END)
    slipping = (wall["slip"] == 1) & (wall["p_n"] > 0)
    assert slipping.sum() > 0.5 * len(wall["p_n"])
    assert np.all(np.abs(wall["tau"][slipping]) >= 0.95 * mu_w * wall["p_n"][slipping])
    # Friction holds the fill up: it acts up the wall on the material.
    assert np.all(wall["tau"][slipping] > 0)


def test_walls_are_impermeable(filled):
    """|v.n| on the walls is bounded by the penalty: below 1% of the largest |v|."""
    _, _, rows = filled
    v_scale = max(np.hypot(r["v_n"], r["v_t"]) for r in rows if r["time"] == FILL_END)
    for wall_name in ("bin_wall", "hopper_wall"):
        wall = stations(rows, wall_name, FILL_END)
        assert np.max(np.abs(wall["v_n"])) < 1e-2 * v_scale
        assert np.median(np.abs(wall["v_n"])) < 1e-3 * v_scale


def test_filled_state_is_static(filled):
    """Holding full gravity as long again changes no wall pressure by 1% (no creep), and
    the walls' slip velocity falls to 1e-4 of the filling's or less: what the solver's force
    tolerance (solver.atol of the weight) leaves (measured 3e-6 on Debian 12, 8e-6 on 13 at
    atol 1e-6)."""
    _, _, rows = filled
    for wall_name in ("bin_wall", "hopper_wall"):
        before, after = stations(rows, wall_name, FILL_END), stations(rows, wall_name, HOLD_END)
        np.testing.assert_allclose(after["y"], before["y"])
        scale = np.max(np.abs(before["p_n"]))
        assert np.max(np.abs(after["p_n"] - before["p_n"])) < 1e-2 * scale
        assert np.max(np.abs(after["v_t"])) < 1e-4 * np.max(np.abs(before["v_t"]))


def test_step_viscosity_leaves_the_filled_state_unchanged(filled, shared_dir, comm):
    """The dashpot on the change of velocity (solver.step_viscosity) acts only while the
    velocity changes: the filled state carries the same wall pressures as the
    rate-independent steps (step_viscosity = 0, which this mesh can still solve): the
    facet means (what the wall carries) to 1% of the largest (measured 0.22%; the nodal
    values, with their forceless P2 mode, 1.7%), and once gravity holds no force of its
    own."""
    _, result, rows = filled
    plain = load_scene("fill", [f"time.t_end={HOLD_END}", f"output.times=[{FILL_END}]",
                                "solver.step_viscosity=0"])
    other = run_scene(plain, shared_dir / "fill-no-step-viscosity", comm, quiet=True)
    assert "step_viscosity" in result.summary["terms"]
    assert "step_viscosity" not in other.summary["terms"]
    others = read_csv(other.directory / "wall_pressure.csv")
    for wall in ("bin_wall", "hopper_wall"):
        for t in (FILL_END, HOLD_END):
            (xa, pa), (xb, pb) = (station_pressures(r, wall, t, "p_n_facet")
                                  for r in (rows, others))
            assert xa == xb
            assert np.max(np.abs(pa - pb)) < 1e-2 * np.max(np.abs(pb))
    # The solver's force tolerance (solver.atol, of the weight) is all that is left.
    assert result.summary["equilibrium_error"] < 10 * SOLVER_ATOL

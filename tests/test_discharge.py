"""Discharge: the behaviour the paper reports (Figs. 3-4), mass balance, the solver's
bookkeeping, and a run made to fail.

The default scene runs 2 s and takes minutes (docs/performance.md); these tests run it with dt = 0.004 s
over 0.3 s, which the measured default run shows is long enough for the rate to settle (it
does within 0.05 s of the gate opening)."""
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import SOLVER_ATOL, station_pressures
from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.outputs.io import HISTORY_COLUMNS, read_csv

pytestmark = pytest.mark.parallel

SHORT = ["time.dt=0.004", "time.t_end=0.3", "output.times=[0.1, 0.2, 0.3]"]


@pytest.fixture(scope="module")
def discharged(shared_dir, comm):
    scene = load_scene("discharge", SHORT)
    result = run_scene(scene, shared_dir / "discharge", comm, quiet=True)
    rows = read_csv(result.directory / "wall_pressure.csv")
    history = read_csv(result.directory / "history.csv")
    return scene, result, rows, history


def hopper_profile(rows, t):
    sel = [r for r in rows if r["wall"] == "hopper_wall" and abs(r["time"] - t) < 1e-9]
    y = np.array([r["y"] for r in sel])
    return y, np.array([r["p_n_facet"] for r in sel])


def settled(history):
    """Converged steps in the last third of the run, with their step sizes as weights."""
    good = [h for h in history if h["converged"] == 1]
    t_end = good[-1]["time"]
    last = [h for h in good if h["time"] > 2 * t_end / 3]
    weights = np.array([h["dt"] for h in last])
    return last, weights / weights.sum()


def test_output_contract(discharged):
    scene, result, rows, history = discharged
    out = result.directory
    for name in ("fields.xdmf", "wall_pressure.csv", "history.csv", "summary.json",
                 "figures/fig3_bin_wall.png", "figures/fig4_hopper_wall.png",
                 "figures/discharge_rate.png"):
        assert (out / name).exists(), name
    assert list(history[0]) == HISTORY_COLUMNS
    summary = json.loads((out / "summary.json").read_text())
    for key in ("jacobian_assemblies", "factorisations", "retries", "mean_iterations_per_step"):
        assert key in summary
    # The BLAS read off the process's memory map: a loaded library, of a kind we know.
    blas = summary["blas"]
    assert blas["blas"] and Path(blas["blas"]).name.startswith("lib")
    assert blas["kind"] == "reference" or blas["kind"].startswith("OpenBLAS")
    assert {"inertia", "momentum_convection", "viscous"} <= set(summary["terms"])
    # The output starts from the filled state and lands on the requested times.
    assert sorted({r["time"] for r in rows}) == pytest.approx([0.0, 0.1, 0.2, 0.3])


def test_solver_bookkeeping(discharged):
    """The default, modified Newton: one PETSc-counted factorisation per assembly, fewer
    than the iterations (the matrix is kept while iterations contract), and a residual per
    iteration and at the start."""
    _, result, _, history = discharged
    summary = result.summary
    assert summary["jacobian_mode"] == "refresh"
    assert len([h for h in history if h["converged"] == 1]) == summary["steps"] == 75
    for h in history:
        assert h["jacobian_assemblies"] == h["factorisations"] <= h["iterations"]
        # A residual at the start and after each iteration; a line search that backtracks
        # asks for more (the gate opening's first steps).
        assert h["residual_evaluations"] >= h["iterations"] + 1
    assert summary["jacobian_assemblies"] == summary["factorisations"] < summary["iterations"]
    assert summary["mean_iterations_per_step"] == pytest.approx(
        sum(h["iterations"] for h in history if h["converged"] == 1) / summary["steps"])


def test_walls_carry_the_weight_and_the_momentum_rate(discharged, tmp_path, comm):
    """The discrete momentum balance of a dynamic step, tested with the constant e_y: the
    walls' vertical reaction is the weight plus the fill's rate of vertical momentum, to
    the solver's tolerance. In the gate opening (mesh 0.1, the first 0.04 s) the walls
    carry 1% less than the weight while the fill speeds up, so the balance without the
    momentum rate would be off by that much (it was printed as the run's equilibrium
    error: 0.16 on a discharge of mesh 0.04 at 0.3 s)."""
    scene = load_scene("discharge", ["geometry.mesh_size=0.1", "time.t_end=0.04",
                                     "output.times=[]", "output.xdmf=false",
                                     "output.figures=false"])
    opening = run_scene(scene, tmp_path / "opening", comm, quiet=True).summary
    settled_run = discharged[1].summary
    for summary in (opening, settled_run):
        weight = summary["weight"]
        imbalance = summary["reaction_vertical"] - weight
        assert summary["equilibrium_error"] < 1e-8
        assert imbalance == pytest.approx(summary["momentum_rate_vertical"], abs=1e-8 * weight)
    assert abs(opening["momentum_rate_vertical"]) > 1e-3 * opening["weight"]


def test_frozen_jacobian_reaches_the_same_wall_pressures(discharged, shared_dir, comm):
    """The paper's quasi-Newton (frozen matrix, one assembly and one factorisation per step,
    as the preconditioner of GMRES on the exact action): same steps and the same wall
    pressures as Newton to the nonlinear tolerance. Both solve to solver.atol of the weight:
    at 1e-6 that left the pressures 1.1e-5 of the largest apart at most (measured on a fresh
    Debian 12 under mpirun -n 2, where MUMPS's run-time scheduling makes each run's rounding
    its own), at 1e-5 (the default) 3.8e-5: bound 20 atol."""
    _, _, rows, history = discharged
    frozen = load_scene("discharge", SHORT + ["time.t_end=0.1", "output.times=[]",
                                              "solver.jacobian=frozen", "solver.linear=krylov"])
    result = run_scene(frozen, shared_dir / "discharge_frozen", comm, quiet=True)
    frozen_history = read_csv(result.directory / "history.csv")
    assert [h["dt"] for h in frozen_history] == [h["dt"] for h in history][:25]
    for h in frozen_history:
        assert h["jacobian_assemblies"] == h["factorisations"] == 1
        assert h["linear_iterations"] >= h["iterations"] > 0  # GMRES on the exact action
    frozen_rows = read_csv(result.directory / "wall_pressure.csv")
    for wall in ("bin_wall", "hopper_wall"):
        (xa, pa), (xb, pb) = (station_pressures(t, wall, 0.1) for t in (rows, frozen_rows))
        assert xa == xb
        assert np.abs(pa - pb).max() < 20 * SOLVER_ATOL * np.abs(pb).max()


def test_outlet_pressure_falls_after_the_gate_opens(discharged):
    _, _, rows, _ = discharged
    y0, p0 = hopper_profile(rows, 0.0)
    y1, p1 = hopper_profile(rows, 0.3)
    top = y0.max()
    near_outlet = y0 < 0.2 * top
    assert p1[y1 < 0.2 * top].mean() < 0.8 * p0[near_outlet].mean()


def test_hopper_pressure_moves_up_toward_the_transition(discharged):
    """The pressure-weighted mean height of the hopper wall's load rises during discharge
    (the stations next to the singular transition corner are left out)."""
    _, _, rows, _ = discharged
    heights = []
    for t in (0.0, 0.3):
        y, p = hopper_profile(rows, t)
        keep = y < 0.9 * y.max()
        heights.append(np.sum(y[keep] * p[keep]) / np.sum(p[keep]))
    hopper_height = max(r["y"] for r in rows if r["wall"] == "hopper_wall")
    assert heights[1] > heights[0] + 0.05 * hopper_height


def test_discharge_rate_settles(discharged):
    *_, history = discharged
    last, _ = settled(history)
    rates = np.array([h["discharge_rate"] for h in last])
    assert rates.min() > 0
    assert (rates.max() - rates.min()) / rates.mean() < 0.10


def test_inflow_equals_outflow_once_settled(discharged):
    """psi = 0 and a stiff bulk: the flow keeps its volume, so what leaves enters."""
    *_, history = discharged
    last, weights = settled(history)
    outflow = np.sum(weights * [h["discharge_rate"] for h in last])
    inflow = np.sum(weights * [h["inflow_rate"] for h in last])
    assert abs(inflow - outflow) < 0.02 * outflow


def test_absurd_step_fails_cleanly(tmp_path, run_cli, comm):
    """Steps of 1 s with 5 iterations cannot converge: the run halves dt down to its floor,
    records every attempt, exits 1 naming the step and where its residual sits, and keeps
    the output so far. Without the dynamic step viscosity: with it (5e5 Pa s at dt = 1 s)
    and the critical-point search such a step converges in 5 iterations on Debian 13."""
    if comm.size > 1:
        pytest.skip("runs its own processes")
    out = tmp_path / "absurd"
    status, stdout, stderr = run_cli(
        "discharge", "-o", out, "--set=time.dt=1.0", "--set=time.t_end=2.0", "--set=time.dt_min=0.25",
        "--set=solver.max_iterations=5", "--set=output.times=[]",
        "--set=solver.dynamic_step_viscosity=0")
    assert status == 1
    message = stderr.strip().splitlines()[-1]
    assert message.startswith("error: step 1 (t = ") and "dt reached its floor" in message
    assert "residual by region: " in message and "largest at (x, y) = (" in message
    assert not out.exists()
    failed = out.with_name("absurd.failed")
    history = read_csv(failed / "history.csv")
    # Halved to the floor, where the last resort is the same step by continuation.
    assert [h["dt"] for h in history] == [1.0, 0.5, 0.25, 0.25]
    assert [h["continuation"] for h in history] == [0, 0, 0, 1]
    assert all(h["converged"] == 0 for h in history)
    rows = read_csv(failed / "wall_pressure.csv")  # the filled state, readable
    assert {r["time"] for r in rows} == {0.0} and len(rows) > 50
    assert (failed / "fields.xdmf").exists() and (failed / "fields" / "fields.h5").exists()


def test_the_folder_holds_what_explain_lists(discharged):
    """--explain's outputs (run_folder.files) are what the run left, file by file."""
    from hopper_fenicsx.outputs.run_folder import files
    _, result, _, _ = discharged
    listed = dict(files(result.problem))
    made = {p.name for p in result.directory.iterdir() if not p.name.startswith(".")}
    expected = {name.rstrip("/") for name in listed} | {"fields"}  # fields/: the XDMF's data
    assert made == expected
    figures = {p.name for p in (result.directory / "figures").iterdir()}
    assert figures == set(listed["figures/"].split(", "))

"""The step solver's choices that change its path, not its answer: the stall and creep
tests, the step controller's backoff, the kept (refreshed) matrix and its redo by Newton, and
the multigrid linear solver. Each path must
reach the wall pressures of full Newton with a direct solve, to the nonlinear tolerance."""
import numpy as np
import pytest
from petsc4py import PETSc

from conftest import SOLVER_ATOL, station_pressures
from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.numerics.step import StepSolver
from hopper_fenicsx.numerics.time_stepping import TimeStepper
from hopper_fenicsx.outputs.io import read_csv
from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL
from hopper_fenicsx.scene.spec import SolverSpec, TimeSpec

COARSE = ["geometry.mesh_size=0.1", "output.times=[]", "output.xdmf=false",
          "output.figures=false"]
REASONS = PETSc.SNES.ConvergedReason


class _Snes:
    """What the convergence test reads of a SNES."""

    def getTolerances(self):
        return 1e-8, 1e-3, 0.0, 200  # rtol, atol, stol, max_it


def _stopper(stall_iterations=5, creep_iterations=0, dynamic=True, budget=0):
    solver = StepSolver.__new__(StepSolver)  # the test reads only these
    solver.spec = SolverSpec(stall_iterations=stall_iterations,
                             creep_iterations=creep_iterations)
    solver.divergence_factor = 1e6
    solver.dynamic, solver.continuing = dynamic, False
    solver.iteration_budget = budget
    return solver


def _stops(norms, stall_iterations=5, creep_iterations=0, dynamic=True, solver=None):
    """The iteration at which StepSolver's test stops `norms`, and its reason."""
    solver = solver or _stopper(stall_iterations, creep_iterations, dynamic)
    for iteration, norm in enumerate(norms):
        reason = solver._converged(_Snes(), iteration, (0.0, 0.0, norm))
        if reason != REASONS.CONVERGED_ITERATING:
            return iteration, reason, solver._stalled
    return None, REASONS.CONVERGED_ITERATING, solver._stalled


def test_the_stall_test_stops_a_wandering_step_and_spares_a_slow_one():
    # Up and down around 1 with no new low 10% below the best (the start: 0.95 and 0.9 are
    # not): stopped 5 iterations after it, as stalled.
    assert _stops([1.0, 0.95, 1.2, 0.9, 1.1, 0.99, 0.97, 1.3]) == (5, REASONS.DIVERGED_MAX_IT,
                                                                   True)
    # A new low resets the count: 0.8 at iteration 3, stopped at 8.
    assert _stops([1.0, 0.95, 1.2, 0.8, 1.1, 0.99, 0.97, 0.9, 1.3, 0.1])[0] == 8
    # A slow but steady decrease (0.85 an iteration, 60 iterations) is never a stall: it
    # reaches the absolute tolerance.
    slow = [0.85 ** k for k in range(60)]
    iteration, reason, stalled = _stops(slow)
    assert reason == REASONS.CONVERGED_FNORM_ABS and not stalled
    assert slow[iteration] < 1e-3 <= slow[iteration - 1]
    # Without the test the wandering sequence runs on.
    assert _stops([1.0, 0.95, 1.2, 0.9, 1.1, 0.99, 0.97, 1.3], 0)[0] is None
    # The default's tests stay PETSc's: relative, divergence.
    assert _stops([1e6, 1e3, 5e-3])[1] == REASONS.CONVERGED_FNORM_RELATIVE
    assert _stops([1.0, 2.0, 2e6])[1] == REASONS.DIVERGED_DTOL


def test_the_creep_test_stops_a_creeping_dynamic_step_only():
    # 2% an iteration: a new low every few iterations (no stall), but the lowest residual
    # does not halve in 30 (0.98^30 = 0.55): stopped at iteration 30, as stalled.
    creeping = [0.98 ** k for k in range(200)]
    assert _stops(creeping, 30, 30) == (30, REASONS.DIVERGED_MAX_IT, True)
    assert _stops(creeping, 30, 0)[0] is None  # off: it runs on
    assert _stops(creeping, 30, 30, dynamic=False)[0] is None  # quasi-static: left alone
    # 4% an iteration halves in 17: never stopped; it reaches the absolute tolerance.
    steady = [0.96 ** k for k in range(200)]
    iteration, reason, stalled = _stops(steady, 30, 30)
    assert reason == REASONS.CONVERGED_FNORM_ABS and not stalled
    # The default discharge's slowest step at mesh 0.1 (dt = 0.002, t = 0.012 s, measured):
    # 39 iterations, the lowest halving in 21-29 of them along the way; it converges.
    step = [342, 312, 279, 251, 226, 203, 183, 165, 148, 133, 132, 131, 129, 128, 127, 126,
            126, 126, 114, 113, 102, 91.7, 90.8, 89.9, 89.0, 88.1, 87.2, 86.4, 86.3, 86.2,
            77.6, 69.8, 64.0, 61.6, 46.0, 38.8, 34.3, 30.8, 0.136, 9.67e-4]
    assert _stops(step, 30, 30)[1] == REASONS.CONVERGED_FNORM_ABS
    assert _stops(step, 30, 20)[2]  # a 20-iteration window would have stopped it


def test_a_doubling_that_fails_at_once_doubles_the_wait():
    """The step controller: halved on failure, doubled back after grow_after (4) good
    steps; a failure right after a doubling makes the next wait 8, then 16, and a full dt
    that holds for 4 steps brings the wait back to 4."""
    stepper = TimeStepper(TimeSpec(dt=0.002, t_end=1.0), [])

    def good(n):
        for _ in range(n):
            stepper.accepted()

    assert stepper.rejected(0.002) and stepper.dt == 0.001
    good(3)
    assert stepper.dt == 0.001
    good(1)
    assert stepper.dt == 0.002  # doubled after 4
    assert stepper.rejected(0.002) and stepper.dt == 0.001  # failed at once: wait 8
    good(7)
    assert stepper.dt == 0.001
    good(1)
    assert stepper.dt == 0.002
    assert stepper.rejected(0.002)  # again at once: wait 16
    good(15)
    assert stepper.dt == 0.001
    good(1)
    assert stepper.dt == 0.002
    good(4)  # the full dt holds: the wait is 4 again
    assert stepper.rejected(0.002) and stepper.dt == 0.001
    good(4)
    assert stepper.dt == 0.002
    # A failure later than the doubled step's own is not a failed doubling.
    good(1)
    assert stepper.rejected(0.002)
    good(4)
    assert stepper.dt == 0.002


def test_a_doubled_step_may_take_twice_the_last_steps_iterations():
    """A step that doubled dt back is stopped once it has taken twice the iterations of
    the step before (at least 10): the two shorter steps it replaces would cost that."""
    stepper = TimeStepper(TimeSpec(dt=0.002, t_end=1.0), [])
    assert stepper.iteration_budget() == 0  # no doubling: no budget
    assert stepper.rejected(0.002)
    for iterations in (30, 12, 7):
        stepper.accepted(iterations)
        assert stepper.iteration_budget() == 0  # still at dt / 2
    stepper.accepted(9)
    assert stepper.dt == 0.002 and stepper.iteration_budget() == 18
    stepper.accepted(40)  # the doubled step converged: the full dt has no budget
    assert stepper.iteration_budget() == 0
    assert stepper.rejected(0.002)
    for _ in range(4):
        stepper.accepted(3)
    assert stepper.iteration_budget() == 10  # the floor of the budget
    # The convergence test stops at the budget, and only a step that has not converged.
    slow = [0.85 ** k for k in range(60)]  # reaches atol (1e-3) at iteration 43
    solver = _stopper(budget=18)
    assert _stops(slow, solver=solver) == (18, REASONS.DIVERGED_MAX_IT, False)
    assert solver._over_budget
    solver = _stopper(budget=50)
    assert _stops(slow, solver=solver)[1] == REASONS.CONVERGED_FNORM_ABS
    assert not solver._over_budget


def test_a_doubled_step_over_its_budget_is_halved_at_once(shared_dir, comm, monkeypatch):
    """The time loop stops a doubled step at its budget and makes it again at the shorter
    dt: no Newton redo and no continuation first. A budget of one iteration (and the run
    started at dt / 2) makes every doubling fail so."""
    monkeypatch.setattr(TimeStepper, "GROWN_BUDGET_FACTOR", 0)
    monkeypatch.setattr(TimeStepper, "GROWN_BUDGET_MIN", 1)
    start = TimeStepper.__init__

    def at_half(self, spec, output_times):
        start(self, spec, output_times)
        self.dt = spec.dt / 2
    monkeypatch.setattr(TimeStepper, "__init__", at_half)
    scene = load_scene("discharge", COARSE + ["time.t_end=0.012"])
    result = run_scene(scene, shared_dir / "over-budget", comm, quiet=True)
    history = result.history
    stopped = [i for i, h in enumerate(history) if h["reason"] == "DIVERGED_OVER_BUDGET"]
    assert stopped and result.summary["retries"] == len(stopped)
    for i in stopped:
        row, again = history[i], history[i + 1]
        assert row["dt"] == pytest.approx(0.002) and row["iterations"] == 1
        assert not row["converged"] and not row["newton_redo"] and not row["continuation"]
        assert again["dt"] == pytest.approx(0.001) and again["converged"]
        assert again["time"] == pytest.approx(row["time"] - 0.001)
    assert history[-1]["time"] == pytest.approx(0.012) and history[-1]["converged"]


def _pressures(result, t):
    rows = read_csv(result.directory / "wall_pressure.csv")
    scene = result.problem.scene
    return {wall: station_pressures(rows, wall, t)
            for wall in map(scene.boundary_with_role, (BIN_WALL, HOPPER_WALL))}


@pytest.fixture(scope="module")
def newton(shared_dir, comm):
    scene = load_scene("discharge", COARSE + ["time.t_end=0.04", "solver.jacobian=newton"])
    return run_scene(scene, shared_dir / "newton", comm, quiet=True)


# Two solves to the same force tolerance (solver.atol of the weight) give wall pressures this
# far apart, relative to the largest: measured 5.4 atol (a kept matrix against Newton in the
# gate opening, atol 1e-5; under 10 at 1e-6), 3.9 atol (GAMG against LU, Debian 13).
SAME_TO = 20 * SOLVER_ATOL


def _assert_same_pressures(a, b, t, tolerance):
    pa, pb = _pressures(a, t), _pressures(b, t)
    for wall in pa:
        (xa, va), (xb, vb) = pa[wall], pb[wall]
        assert xa == xb
        assert np.abs(va - vb).max() < tolerance * np.abs(vb).max(), wall


@pytest.mark.parallel
def test_a_kept_matrix_that_fails_is_redone_by_newton(newton, shared_dir, comm,
                                                      monkeypatch):
    """A matrix kept while iterations contract by 0.99 (a chord iteration on the last
    refreshed matrix) stalls in the gate opening (a stall here: 8 iterations without a new
    low); each such attempt is made again by Newton from the step's start before any
    shorter step is tried, and the run ends where Newton's does."""
    # atol 1e-6: at the default 1e-5 the kept matrix sometimes gets there before it stalls
    # (a fresh Debian 12 clone under mpirun -n 2 made no redo), and the redo is the subject.
    scene = load_scene("discharge", COARSE + ["time.t_end=0.04", "solver.refresh_ratio=0.99",
                                              "solver.stall_iterations=8", "solver.atol=1e-6"])
    result = run_scene(scene, shared_dir / "kept", comm, quiet=True)
    history = read_csv(result.directory / "history.csv")
    redone = [h for h in history if h["newton_redo"] == 1]
    assert redone, "no attempt failed on the kept matrix"
    for h in redone:
        assert h["iterations"] > h["jacobian_assemblies"]  # the kept matrix's iterations
    # A step given up (then halved) was one that Newton failed too.
    assert all(h["newton_redo"] == 1 for h in history if h["converged"] == 0)
    assert max(h["time"] for h in history) == pytest.approx(0.04)
    # A redo by Newton that also fails halves the step (it happens at random under MPI: a
    # parallel factorisation's sums are not made in one order, and the attempt sits near
    # its stall limit). The run then takes other step lengths than Newton's, and a step
    # length changes the pressures by more than the solver's tolerance (5% when every
    # step is halved here), so the reference is Newton along this run's own steps.
    path = [h["dt"] for h in history if h["converged"] == 1]
    reference = newton
    if path != [h["dt"] for h in read_csv(newton.directory / "history.csv")]:
        reference = _newton_along(path, shared_dir / "newton-along", comm, monkeypatch)
    _assert_same_pressures(result, reference, 0.04, SAME_TO)


def _newton_along(path, directory, comm, monkeypatch):
    """Newton's run (at the default tolerance) made with the step lengths `path`."""
    scene = load_scene("discharge", COARSE + ["time.t_end=0.04", "solver.jacobian=newton"])
    lengths, propose = iter(path), TimeStepper.propose

    def along(self, t, cfl_per_second=0.0):  # the fill before it keeps its own steps
        return next(lengths) if self.spec == scene.time else propose(self, t, cfl_per_second)
    monkeypatch.setattr(TimeStepper, "propose", along)
    result = run_scene(scene, directory, comm, quiet=True)
    assert result.summary["retries"] == 0  # else a length of `path` went to a retry
    return result


@pytest.mark.parallel
def test_the_default_keeps_its_matrix_and_reaches_newtons_pressures(newton, shared_dir,
                                                                    comm):
    scene = load_scene("discharge", COARSE + ["time.t_end=0.04"])
    assert scene.solver.jacobian == "refresh"
    result = run_scene(scene, shared_dir / "default", comm, quiet=True)
    summary = result.summary
    assert summary["retries"] == 0 and summary["steps"] == newton.summary["steps"]
    # A tenth fewer factorisations than Newton at least (measured: 90 against 106 here,
    # 2.66 against 4.27 a step on the default mesh), for no more than one iteration a step
    # more.
    assert summary["factorisations"] <= 0.9 * newton.summary["factorisations"]
    assert summary["iterations"] <= newton.summary["iterations"] + summary["steps"]
    assert summary["jacobian_assemblies"] == summary["factorisations"]
    _assert_same_pressures(result, newton, 0.04, SAME_TO)


@pytest.mark.parallel
def test_multigrid_reaches_the_direct_solves_pressures(newton, shared_dir, comm):
    """solver.linear = "amg": GMRES with algebraic multigrid (ML or GAMG) instead of LU, in
    Newton's iteration: every step converges at the direct solve's step length, to the
    same wall pressures. (With ML, Debian 12, the Newton iterations are the direct solve's
    too; GAMG, Debian 13, stops GMRES short of 1e-6 at times, and a step takes more.)"""
    scene = load_scene("discharge", COARSE + ["time.t_end=0.01", "solver.jacobian=newton",
                                              "solver.linear=amg"])
    result = run_scene(scene, shared_dir / "amg", comm, quiet=True)
    history = read_csv(result.directory / "history.csv")
    reference = read_csv(newton.directory / "history.csv")[:len(history)]
    assert [h["dt"] for h in history] == [h["dt"] for h in reference]
    assert all(h["converged"] == 1 for h in history)
    assert all(h["linear_iterations"] > h["iterations"] for h in history)
    short = load_scene("discharge", COARSE + ["time.t_end=0.01", "solver.jacobian=newton"])
    direct = run_scene(short, shared_dir / "direct", comm, quiet=True)
    _assert_same_pressures(result, direct, 0.01, SAME_TO)  # GAMG at atol 1e-5: 3.9 atol


@pytest.mark.parallel
def test_rounded_friction_shortens_the_continuation_not_the_answer(shared_dir, comm,
                                                                   monkeypatch):
    """A fill over a 45-degree hopper (its walls near their friction angle) goes by
    continuation in its first step; the stages' rounded stick-slip corner takes it in
    fewer iterations (measured 45 against 66) to the sharp law's pressures (3.8e-5)."""
    overrides = ["geometry.mesh_size=0.1", "geometry.half_angle=45",
                 "output.xdmf=false", "output.figures=false"]
    runs, default = {}, StepSolver.ROUNDING
    for rounding in (default, None):
        monkeypatch.setattr(StepSolver, "ROUNDING", rounding)
        runs[rounding] = run_scene(load_scene("fill", overrides),
                                   shared_dir / f"rounding_{rounding}", comm, quiet=True)
    rounded, sharp = (read_csv(runs[k].directory / "history.csv")[0]
                      for k in (default, None))
    assert rounded["continuation"] == sharp["continuation"] == 1
    assert rounded["iterations"] < 0.85 * sharp["iterations"]
    _assert_same_pressures(runs[default], runs[None], 1.0, SAME_TO)


def test_auto_takes_the_multigrid_for_a_large_3d_mesh_only():
    """solver.linear = "auto" (the default): the multigrid for a 3-D mesh past
    AUTO_MULTIGRID_DOFS velocity dofs, the LU for a smaller one and for any section; a
    chosen solver is kept whatever the mesh."""
    from hopper_fenicsx.scene.tables import AUTO_MULTIGRID_DOFS
    spec = SolverSpec()
    assert spec.linear == "auto"
    assert spec.resolved(3, AUTO_MULTIGRID_DOFS + 1).linear == "amg"
    assert spec.resolved(3, AUTO_MULTIGRID_DOFS).linear == "direct"
    assert spec.resolved(2, 100 * AUTO_MULTIGRID_DOFS).linear == "direct"
    for chosen in ("direct", "krylov", "amg"):
        assert SolverSpec(linear=chosen).resolved(3, 10 * AUTO_MULTIGRID_DOFS).linear == chosen


def test_auto_stick_stiffness_by_volumetric_form_and_carried_into_the_fill():
    """solver.stick_penalty = "auto": 100 E / h with the full volumetric form, 10 with
    B-bar's cell mean, a chosen value kept; a discharge's fill (initial.from_scene) runs
    with the discharge's wall stiffnesses, so that its end state is in equilibrium in the
    discharge's wall terms (p_n is the normal penalty times the fill's gap)."""
    from hopper_fenicsx import load_scene
    from hopper_fenicsx.run.drive import preceding_scene
    spec = SolverSpec()
    assert spec.stick_penalty == "auto"
    assert spec.resolved(3, 10).stick_penalty == spec.resolved(2, 10).stick_penalty == 100.0
    assert SolverSpec(volumetric="cell_mean").resolved(3, 10).stick_penalty == 10.0
    assert SolverSpec(stick_penalty=3.0, volumetric="cell_mean").resolved(
        3, 10).stick_penalty == 3.0
    scene = load_scene("discharge", ["solver.penalty=50", "solver.stick_penalty=7"])
    fill = preceding_scene(scene)
    assert (fill.solver.penalty, fill.solver.stick_penalty) == (50.0, 7.0)
    assert preceding_scene(load_scene("discharge")).solver.stick_penalty == "auto"

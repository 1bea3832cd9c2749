"""The time loop: step sizes (TimeStepper: the scene's dt, landing on output times, halved
after a failure, doubled back, capped by a Courant number), and `simulate`, which drives
the step solver from t = 0 or a checkpoint to t_end, retrying failed steps, and calls the
run's output, checkpoint and progress hooks after each accepted one."""
from __future__ import annotations

import math
import time as timer
from dataclasses import dataclass

from hopper_fenicsx.errors import SolverError
from hopper_fenicsx.numerics.step import OVER_BUDGET, StepSolver


class TimeStepper:
    """Step sizes: the scene's dt, landing on output times, halved after a failed step
    (down to `time.dt_min`), doubled back after `time.grow_after` good steps (twice as many
    after each doubling that failed at once, until the full dt holds again), and capped by
    the stress convection's Courant number if `time.max_cfl` is set.

    A step that doubled dt back gets an iteration budget (`iteration_budget`): the two
    steps at the shorter dt that it replaces take about twice the last step's iterations,
    so an attempt that has not converged in that many already costs more than they would;
    it is stopped and halved like a failure (its measurements: docs/performance.md).
    """

    GROWN_BUDGET_FACTOR = 2  # times the last accepted step's iterations
    GROWN_BUDGET_MIN = 10  # iterations, whatever the last step took

    def __init__(self, spec, output_times):
        self.spec = spec
        self.dt = spec.dt
        self.targets = sorted(t for t in output_times if 0 < t < spec.t_end) + [spec.t_end]
        self.good_steps = 0
        self.wait = spec.grow_after  # good steps at a reduced dt before it doubles
        self.just_grew = False  # dt doubled for the step now being made
        self.last_iterations = 0  # the last accepted step's

    def finished(self, t: float) -> bool:
        return t >= self.spec.t_end - 1e-9 * self.spec.dt

    def propose(self, t: float, cfl_per_second: float = 0.0) -> float:
        dt = self.dt
        if self.spec.max_cfl > 0 and cfl_per_second > 0:
            dt = min(dt, self.spec.max_cfl / cfl_per_second)
        target = next(x for x in self.targets if x > t + 1e-9 * self.spec.dt)
        if target - t < dt * (1 + 1e-6):
            return target - t
        # Don't leave a sliver before the target: split the rest evenly.
        return (target - t) / math.ceil((target - t) / dt - 1e-9)

    def iteration_budget(self) -> int:
        """The iterations the step now being made may take (0: no budget of this kind)."""
        if not self.just_grew:
            return 0
        return max(self.GROWN_BUDGET_MIN, self.GROWN_BUDGET_FACTOR * self.last_iterations)

    def accepted(self, iterations: int = 0) -> None:
        self.last_iterations = iterations
        self.good_steps += 1
        self.just_grew = False
        if self.dt < self.spec.dt and self.good_steps >= self.wait:
            self.dt, self.good_steps = min(self.spec.dt, 2 * self.dt), 0
            self.just_grew = True
        elif self.dt >= self.spec.dt and self.good_steps >= self.spec.grow_after:
            self.wait = self.spec.grow_after  # the full dt holds again

    def rejected(self, dt: float) -> bool:
        """Halve; False if dt was already at the floor. A step that fails right after dt
        doubled back doubles the wait before the next doubling (docs/performance.md)."""
        if self.just_grew:
            self.wait *= 2
        self.just_grew = False
        self.good_steps = 0
        if dt <= self.spec.dt_floor * (1 + 1e-9):
            return False
        self.dt = max(self.spec.dt_floor, dt / 2)
        return True


@dataclass
class RunRecord:
    """What the time loop measured."""
    history: list  # one dict per attempted step (failed attempts have converged = 0)
    runtime_s: float
    jacobian_assemblies: int
    factorisations: int
    iterations: int
    retries: int
    steps: int


class Interrupted(Exception):
    """The run was asked to stop (SIGINT, SIGTERM) and stopped after a committed step."""

    def __init__(self, t: float, step: int, signal_number: int):
        super().__init__(f"interrupted after step {step} (t = {t:.6g} s)")
        self.t, self.step, self.signal_number = t, step, signal_number


def simulate(problem, on_output=None, log=print, progress=None, resume: dict | None = None,
             on_checkpoint=None, stop_requested=None, warn=None, on_step=None) -> RunRecord:
    """Backward Euler from t = 0 (or a checkpoint's loop state `resume`) to t_end.

    After each accepted step: `on_step(t)` (collective), `progress.update(t, steps,
    retries)` (progress.Progress),
    `on_output(t)` at output steps, `on_checkpoint(loop_state)` every
    `output.checkpoint_every` steps, after output steps and at the end, and
    `stop_requested()` (collective: a signal number, or 0) which, if set, checkpoints and
    raises Interrupted. `warn(line)` (default: `log`) reports what a user must see even
    when the log is silenced: `solver.petsc` options no PETSc object read. A step that fails
    (no convergence, a non-finite value, a failed linear solve) is retried from the same
    committed state with half the step; SolverError once dt is at its floor.
    """
    scene = problem.scene
    stepper = TimeStepper(scene.time, scene.output.times)
    full_weight = scene.material.rho * scene.loading.gravity * problem.assemble_total(
        1.0 * problem.ctx.dx)
    solver = StepSolver(problem, scene.solver,
                        force_scale=max(full_weight, scene.material.E * 1e-6))
    loop = _TimeLoop(problem, solver, stepper, log=log, warn=warn, on_output=on_output,
                     progress=progress, on_checkpoint=on_checkpoint,
                     stop_requested=stop_requested, on_step=on_step)
    start = timer.perf_counter()
    if resume is not None:
        loop.restore(resume)
    try:
        while not stepper.finished(loop.t):
            row, result, dt = loop.attempt()
            if not result.converged:
                loop.failed(result, dt)
                continue
            loop.accepted(row, result, dt)
    finally:
        assemblies = solver.jacobian_assemblies
        factorisations = solver.factorisations.count()
        solver.destroy()
    history = loop.history
    converged = [h for h in history if h["converged"]]
    return RunRecord(history=history, runtime_s=timer.perf_counter() - start,
                     jacobian_assemblies=assemblies, factorisations=factorisations,
                     iterations=sum(h["iterations"] for h in converged), retries=loop.retries,
                     steps=len(converged))


def _history_row(step: int, t: float, dt: float, result, continuation: bool) -> dict:
    """The history's row of an attempt at step `step` from `t` with `dt`."""
    return {"step": step, "time": t + dt, "dt": dt,
            "converged": int(result.converged), "reason": result.reason,
            "iterations": result.iterations, "residual": result.residual,
            "jacobian_assemblies": result.jacobian_assemblies,
            "residual_evaluations": result.residual_evaluations,
            "factorisations": result.factorisations,
            "linear_iterations": result.linear_iterations,
            "seconds": result.seconds, "assembly_seconds": result.assembly_seconds,
            "solve_seconds": result.solve_seconds,
            "return_map_seconds": result.return_map_seconds,
            "last_contraction": result.last_contraction,
            "continuation": int(continuation),
            "newton_redo": int(result.newton_redo),
            "norms": result.norms}


class _TimeLoop:
    """simulate's state between steps (the time, the steps, the retries, the history, the
    output times still ahead, whether the next attempt goes by continuation) and what
    follows an attempt: a retry after a failure, the hooks after an accepted step."""

    def __init__(self, problem, solver, stepper, log, warn, on_output, progress,
                 on_checkpoint, stop_requested, on_step):
        self.problem, self.scene, self.solver, self.stepper = (problem, problem.scene,
                                                               solver, stepper)
        self.log, self.warn, self.on_output, self.progress = log, warn, on_output, progress
        self.on_checkpoint, self.stop_requested = on_checkpoint, stop_requested
        self.on_step = on_step
        self.history, self.t, self.step, self.retries = [], 0.0, 0, 0
        self.continuation = False  # this step goes by continuation (see failed())
        self.pending_outputs = sorted(self.scene.output.times)

    def restore(self, resume: dict) -> None:
        """Continue from a checkpoint's loop state (loop_state)."""
        stepper = self.stepper
        self.history = [dict(row, norms=tuple(row["norms"])) for row in resume["history"]]
        self.t, self.step, self.retries = resume["t"], resume["step"], resume["retries"]
        stepper.dt, stepper.good_steps = resume["dt"], resume["good_steps"]
        stepper.wait = resume.get("grow_wait", stepper.wait)
        stepper.just_grew = resume.get("just_grew", False)
        accepted = [row for row in self.history if row["converged"]]
        stepper.last_iterations = accepted[-1]["iterations"] if accepted else 0
        self.pending_outputs = [x for x in self.pending_outputs
                                if x > self.t + 1e-9 * stepper.dt]

    def loop_state(self) -> dict:
        stepper = self.stepper
        return {"t": self.t, "step": self.step, "retries": self.retries, "dt": stepper.dt,
                "good_steps": stepper.good_steps, "grow_wait": stepper.wait,
                "just_grew": stepper.just_grew,
                "history": [dict(row, norms=list(row["norms"])) for row in self.history]}

    def attempt(self):
        """Solve the next step from the committed state; its row (in the history), its
        StepResult and its dt."""
        problem, solver, stepper, t = self.problem, self.solver, self.stepper, self.t
        dt = stepper.propose(t, problem.convection_cfl_per_second())
        problem.set_time(t + dt, dt)
        # A step from rest onto unloaded walls (the stress-free state at the apex of a
        # cohesionless cone, friction without a derivative) goes by continuation at once.
        self.continuation = self.continuation or solver.starts_from_rest_on_unloaded_walls()
        solver.iteration_budget = 0 if self.continuation else stepper.iteration_budget()
        result = solver.solve_with_continuation() if self.continuation else solver.solve()
        row = _history_row(self.step + 1, t, dt, result, self.continuation)
        self.history.append(row)
        return row, result, dt

    def failed(self, result, dt: float) -> None:
        """After a failed attempt: the next one by continuation, or at half the step;
        SolverError once dt is at its floor."""
        scene, step, t = self.scene, self.step, self.t
        self.retries += 1
        where = (f"step {step + 1} (t = {t + dt:.6g} s, dt = {dt:.3g} s) did not "
                 f"converge: {result.reason} after {result.iterations} iterations, "
                 f"residual {result.residual:.3e} ({self.solver.diagnose()})")
        # Quasi-static: the same step again by continuation first (a smaller step
        # of a homogeneous problem, like the first step of a fill, is no easier);
        # dynamic: half the step first (its predictor v^n gets closer), and
        # continuation only at the floor. Continuation changes the path, not the
        # answer.
        # A doubled step over its budget goes back to the shorter dt at once.
        at_floor = dt <= scene.time.dt_floor * (1 + 1e-9)
        over_budget = result.reason == OVER_BUDGET
        if not self.continuation and not over_budget and (
                scene.loading.quasi_static or at_floor):
            self.continuation = True
            self.log(f"{where}; retrying by continuation in an artificial viscosity")
            return
        self.continuation = self.continuation and scene.loading.quasi_static
        if not self.stepper.rejected(dt):
            norms = ", ".join(f"{n:.2e}" for n in result.norms[-6:])
            error = SolverError(f"{where}; dt reached its floor "
                                f"{scene.time.dt_floor:.3g} s after {self.retries} retries; "
                                f"last residuals {norms}")
            error.history, error.last_good_time = self.history, t
            raise error
        self.log(f"{where}; retrying with dt = {self.stepper.dt:.3g} s")

    def accepted(self, row: dict, result, dt: float) -> None:
        """Commit a converged step; then the hooks: step, progress, output, checkpoint,
        and Interrupted if a stop was asked for."""
        problem, solver, stepper = self.problem, self.solver, self.stepper
        self.continuation = False
        if self.step == 0 and solver.spec.petsc:
            unused = solver.unused_user_options()
            if unused:
                (self.warn or self.log)(
                    f"solver.petsc: {' '.join('-' + key for key in unused)} not used by "
                    "any PETSc object of this run (misspelt, or for a type not in use)")
        problem.commit()
        self.step, self.t = self.step + 1, self.t + dt
        step, t = self.step, self.t
        stepper.accepted(result.iterations)
        row.update(problem.step_quantities())
        if self.on_step is not None:
            self.on_step(t)
        if self.progress is not None:
            self.progress.update(t, step, self.retries)
        output = self.scene.output
        due = output.every and step % output.every == 0
        while self.pending_outputs and self.pending_outputs[0] <= t + 1e-9 * dt:
            self.pending_outputs.pop(0)
            due = True
        if self.on_output is not None and (due or stepper.finished(t)):
            self.on_output(t)
        every = output.checkpoint_every
        signal_number = self.stop_requested() if self.stop_requested is not None else 0
        if self.on_checkpoint is not None and (due or stepper.finished(t) or signal_number
                                               or (every and step % every == 0)):
            self.on_checkpoint(self.loop_state())
            # A run resumed from here starts without a kept matrix; so does this one,
            # and both take the same path (a resumed run equals the uninterrupted one).
            solver.forget_matrix()
        if signal_number and not stepper.finished(t):
            stop = Interrupted(t, step, signal_number)
            stop.history = self.history
            raise stop

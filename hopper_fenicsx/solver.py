"""PETSc SNES for one backward-Euler step, and the time loop that drives it.

Default: the paper's quasi-Newton iteration (eq. 28). The Jacobian is assembled once, at
the start of each step (at v^n and the committed history), and reused for every iteration of
that step: `-snes_lag_jacobian` is larger than the iteration cap and does not persist across
solves, so with LU one factorisation serves the whole step. `solver.jacobian = "newton"` (or
`--petsc "-snes_lag_jacobian 1"`) gives full Newton; any SNES type is an option away.
"""
from __future__ import annotations

import math
import time as timer
from dataclasses import dataclass

import dolfinx.fem.petsc
import numpy as np
from petsc4py import PETSc

from . import compat
from .errors import SceneError, SolverError

OPTIONS_PREFIX = "hopper_"

_REASONS = {v: k for k, v in vars(PETSc.SNES.ConvergedReason).items() if isinstance(v, int)}


def parse_petsc_options(text: str) -> dict:
    """'-a 1 -b -c x' -> {'a': '1', 'b': None, 'c': 'x'}."""
    options, key = {}, None
    for token in text.split():
        if token.startswith("-") and not _is_number(token):
            key = token.lstrip("-")
            options[key] = None
        elif key is not None:
            options[key] = token if options[key] is None else f"{options[key]} {token}"
        else:
            raise ValueError(f"PETSc option value '{token}' has no option name before it")
    return options


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


@dataclass
class StepResult:
    converged: bool
    reason: str
    iterations: int
    residual: float
    linear_iterations: int
    jacobian_assemblies: int
    seconds: float


class StepSolver:
    """SNES on the problem's residual; every PETSc object has the `hopper_` prefix."""

    def __init__(self, problem, force_scale: float):
        self.problem = problem
        spec = problem.scene.solver
        comm = problem.comm
        self.jacobian_assemblies = 0

        lag = 1 if spec.jacobian == "newton" else spec.max_iterations + 1
        defaults = {
            "snes_type": "newtonls", "snes_linesearch_type": "basic",
            "snes_lag_jacobian": lag, "snes_lag_jacobian_persists": "false",
            "snes_max_it": spec.max_iterations, "snes_rtol": spec.rtol,
            "snes_atol": spec.atol * force_scale, "snes_stol": 0.0,
            "snes_divergence_tolerance": -1,
            "ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps",
        }
        try:
            user = parse_petsc_options(spec.petsc)
        except ValueError as err:
            raise SceneError("solver.petsc", str(err)) from None
        options = PETSc.Options()
        for key, value in {**defaults, **user}.items():
            options[OPTIONS_PREFIX + key] = "" if value is None else value

        self.A = dolfinx.fem.petsc.create_matrix(problem.jacobian_form)
        self.b = dolfinx.fem.petsc.create_vector(problem.residual_form)
        self.x = dolfinx.fem.petsc.create_vector(problem.residual_form)
        self.snes = PETSc.SNES().create(comm)
        self.snes.setOptionsPrefix(OPTIONS_PREFIX)
        self.snes.setFunction(self._residual, self.b)
        self.snes.setJacobian(self._jacobian, self.A)
        self.A.setOptionsPrefix(OPTIONS_PREFIX + "jacobian_")
        self.snes.setFromOptions()
        self.snes.getKSP().setFromOptions()

    # --- callbacks -----------------------------------------------------------------------
    def _set_iterate(self, x):
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        x.copy(compat.petsc_vec(self.problem.v))
        self.problem.v.x.scatter_forward()

    def _residual(self, snes, x, b):
        self._set_iterate(x)
        with b.localForm() as local:
            local.set(0.0)
        p = self.problem
        p.before_residual()
        dolfinx.fem.petsc.assemble_vector(b, p.residual_form)
        compat.apply_lifting(b, [p.jacobian_form], [p.bcs], [x], -1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        compat.set_bc(b, p.bcs, x, -1.0)

    def _jacobian(self, snes, x, A, P):
        self._set_iterate(x)
        self.problem.before_jacobian()
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(A, self.problem.jacobian_form, self.problem.bcs)
        A.assemble()
        self.jacobian_assemblies += 1

    # --- one step ------------------------------------------------------------------------
    def solve(self) -> StepResult:
        """Solve the current step from v^n (the paper's initial iterate)."""
        p = self.problem
        start = timer.perf_counter()
        assemblies = self.jacobian_assemblies
        compat.petsc_vec(p.v_n).copy(self.x)
        compat.set_bc(self.x, p.bcs)  # the iterate carries the step's prescribed values
        self.snes.solve(None, self.x)
        reason = self.snes.getConvergedReason()
        residual = self.snes.getFunctionNorm()
        finite = math.isfinite(residual) and np.isfinite(self.x.norm())
        ksp_reason = self.snes.getKSP().getConvergedReason()
        converged = reason > 0 and finite and ksp_reason >= 0
        self._set_iterate(self.x)
        name = _REASONS.get(reason, str(reason))
        if not finite:
            name = "NON_FINITE"
        elif ksp_reason < 0:
            name = f"LINEAR_SOLVER_{ksp_reason}"
        return StepResult(converged=converged, reason=name,
                          iterations=self.snes.getIterationNumber(), residual=residual,
                          linear_iterations=self.snes.getLinearSolveIterations(),
                          jacobian_assemblies=self.jacobian_assemblies - assemblies,
                          seconds=timer.perf_counter() - start)

    def destroy(self):
        for obj in (self.snes, self.A, self.b, self.x):
            obj.destroy()


def output_steps(times, t_end: float, dt: float, every: int) -> set[int]:
    """Step numbers whose end time is an output time (the last step always is)."""
    steps = max(1, int(math.ceil(t_end / dt - 1e-9)))
    chosen = {steps}
    for t in times:
        if t <= t_end + 1e-12:
            chosen.add(min(steps, max(1, int(round(t / dt)))))
    if every:
        chosen.update(range(every, steps + 1, every))
    return chosen


@dataclass
class RunRecord:
    """What the time loop measured."""
    history: list  # one dict per step
    runtime_s: float
    jacobian_assemblies: int
    iterations: int


def simulate(problem, on_output=None, log=print) -> RunRecord:
    """Backward Euler from t = 0 to t_end; `on_output(t)` after each output step."""
    scene = problem.scene
    dt, t_end = scene.time.dt, scene.time.t_end
    steps = max(1, int(math.ceil(t_end / dt - 1e-9)))
    outputs = output_steps(scene.output.times, t_end, dt, scene.output.every)
    full_weight = scene.material.rho * scene.loading.gravity * problem.assemble_total(
        1.0 * problem.ctx.dx)
    solver = StepSolver(problem, force_scale=max(full_weight, scene.material.E * 1e-6))
    history, start, t = [], timer.perf_counter(), 0.0
    try:
        for step in range(1, steps + 1):
            t_next = min(step * dt, t_end)
            problem.set_time(t_next, t_next - t)
            result = solver.solve()
            history.append({"step": step, "time": t_next, "dt": t_next - t,
                            "iterations": result.iterations, "residual": result.residual,
                            "converged": int(result.converged),
                            "jacobian_assemblies": result.jacobian_assemblies,
                            "seconds": result.seconds})
            if not result.converged:
                error = SolverError(
                    f"step {step} (t = {t_next:.6g} s, dt = {t_next - t:.3g} s) did not "
                    f"converge: {result.reason} after {result.iterations} iterations, "
                    f"residual {result.residual:.3e}")
                error.history = history
                raise error
            problem.commit()
            t = t_next
            log(f"step {step:4d}  t = {t:8.4f} s  iterations {result.iterations:3d}  "
                f"residual {result.residual:.2e}")
            if on_output is not None and step in outputs:
                on_output(t)
    finally:
        assemblies = solver.jacobian_assemblies
        solver.destroy()
    return RunRecord(history=history, runtime_s=timer.perf_counter() - start,
                     jacobian_assemblies=assemblies,
                     iterations=sum(h["iterations"] for h in history))

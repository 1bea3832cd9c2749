"""One backward-Euler step: PETSc SNES on the problem's residual, with the Jacobian and
linear modes of `solver.jacobian` and `solver.linear`, a convergence test with stall and
budget stops, the Newton redo of a failed attempt on a kept matrix, continuation in an
artificial viscosity, and the elastic predictor of the friction walls' ties.

`solver.jacobian` picks how often the Jacobian matrix is assembled (and LU-factored):
"frozen" is the paper's quasi-Newton iteration (eq. 28: once per step, at the step's first
iterate), "newton" every iteration, "refresh" when convergence slows. `solver.linear` picks
what an iteration solves with that factorisation: "direct" applies it alone; "krylov" runs
GMRES on the current iterate's exact Jacobian, applied matrix-free, preconditioned by it.
Any SNES type or line search is a PETSc option away (`--petsc`).
"""
from __future__ import annotations

import dataclasses
import math
import time as timer
from dataclasses import dataclass

import dolfinx.fem.petsc
import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from hopper_fenicsx.numerics.linear import (
    JacobianAction,
    _FactorisationCounter,
    direct_lu,
    rigid_body_modes,
    smooth_finest_level_by_sor,
)
from hopper_fenicsx.numerics.options import (
    _options,
    _PrefixedOptions,
    line_search_for,
    parse_petsc_options,
)
from hopper_fenicsx.platform import compat

_REASONS = {v: k for k, v in vars(PETSc.SNES.ConvergedReason).items() if isinstance(v, int)}

# The reason of an attempt stopped by its iteration budget (TimeStepper.iteration_budget).
OVER_BUDGET = "DIVERGED_OVER_BUDGET"


@dataclass
class StepResult:
    converged: bool
    reason: str
    iterations: int
    residual: float
    linear_iterations: int
    jacobian_assemblies: int
    factorisations: int
    seconds: float
    assembly_seconds: float
    return_map_seconds: float
    norms: tuple = ()  # the residual norm at every iteration, the start's first
    residual_evaluations: int = 0  # each with the return map on its iterate
    newton_redo: bool = False  # an attempt failed on a kept matrix was made again by Newton

    @property
    def last_contraction(self) -> float | None:
        """|F_k| / |F_k-1| of the step's last iteration; None (an empty cell, never a NaN
        in an output) if it took none."""
        if len(self.norms) < 2 or self.norms[-2] == 0:
            return None
        return self.norms[-1] / self.norms[-2]

    @property
    def solve_seconds(self) -> float:
        """Linear solves (factorisations and back-solves) and SNES bookkeeping."""
        return max(0.0, self.seconds - self.assembly_seconds - self.return_map_seconds)


def _combine(a: StepResult, b: StepResult) -> StepResult:
    """Two solves of one step as one record (counts and times added, b's outcome)."""
    return StepResult(converged=b.converged, reason=b.reason,
                      iterations=a.iterations + b.iterations, residual=b.residual,
                      linear_iterations=a.linear_iterations + b.linear_iterations,
                      jacobian_assemblies=a.jacobian_assemblies + b.jacobian_assemblies,
                      factorisations=a.factorisations + b.factorisations,
                      seconds=a.seconds + b.seconds,
                      assembly_seconds=a.assembly_seconds + b.assembly_seconds,
                      return_map_seconds=a.return_map_seconds + b.return_map_seconds,
                      norms=a.norms + b.norms,
                      residual_evaluations=a.residual_evaluations + b.residual_evaluations,
                      newton_redo=a.newton_redo or b.newton_redo)


class StepSolver:
    """SNES on the problem's residual; every PETSc object has the `hopper_` prefix.

    Jacobian modes (`solver.jacobian`):
    - "frozen": assembled at the step's initial iterate (v^n, s^n) and reused for all its
      iterations, as eq. (28) does: one assembly and one factorisation per step;
    - "newton": reassembled every iteration;
    - "refresh": kept across iterations and steps and reassembled only when an iteration
      contracts the residual by less than `solver.refresh_ratio` (modified Newton), or when
      the step length changed; an attempt that fails on a kept matrix is redone by Newton.
    With `solver.linear = "krylov"` that matrix preconditions GMRES on `JacobianAction`,
    whose tangent follows every iterate: the iteration converges like Newton's while the
    matrix, and so the factorisation, stays frozen.
    SNES itself is set to ask every iteration (its lag options would not reset per step on
    every PETSc the project supports); the callback decides.

    `spec`: the scene's SolverSpec, which the solver reads its settings from.
    """

    def __init__(self, problem, spec, force_scale: float):
        self.problem = problem
        spec = spec.resolved(problem.mesh.geometry.dim, problem.dofs)  # as the problem's
        self.spec = spec
        self.jacobian_assemblies = 0
        self.residual_evaluations = 0
        self.assembly_seconds = 0.0
        self.factorisations = _FactorisationCounter()

        # SNES asks for a Jacobian every iteration; `_jacobian` decides whether to assemble
        # one. A matrix left untouched keeps its PETSc state, so the LU factors are reused.
        self.krylov = spec.linear == "krylov" and spec.jacobian != "newton"
        self.line_search = line_search_for(spec, problem)
        values = _options(spec, force_scale, self.line_search)
        self.options = _PrefixedOptions(values)
        # GAMG's finest level smoothed by SOR (linear.smooth_finest_level_by_sor), unless
        # solver.petsc chooses the levels' smoothers itself.
        self._sor_on_finest_level = spec.linear == "amg" and "mg_levels" not in spec.petsc
        self.divergence_factor = float(values["snes_divergence_tolerance"])
        self._make_operators()
        self._make_snes()
        self._norms: list[float] = []
        self._have_jacobian = False
        self._assembled_dt = None  # the step length the matrix was assembled for
        self._newton_only = False  # a kept factorisation's failed attempt is redone by Newton
        self._stalled = False
        self._over_budget = False
        # Iterations an attempt may take before it stops (0: no limit but the others); the
        # time loop sets it for a step that doubled dt back (TimeStepper.iteration_budget).
        self.iteration_budget = 0
        self._best = (math.inf, 0)  # the step's smallest residual norm so far, and where
        self._lowest: list[float] = []
        self.dynamic = not problem.scene.loading.quasi_static  # creep_iterations applies
        self._predictor = None  # a KSP of its own for the tie predictor, made when needed
        # The forms the callbacks assemble: the problem's, or during a continuation retry
        # the same with the artificial viscosity term (compiled on first use).
        self.forms = problem.forms
        self.continuing = False

    def _make_operators(self) -> None:
        """The Jacobian matrix A (with the rigid-body modes for "amg"), the operator the
        Krylov method applies (A, or the matrix-free action), the residual and iterate."""
        problem, spec, prefix = self.problem, self.spec, self.options.prefix
        comm = problem.comm
        self.A = dolfinx.fem.petsc.create_matrix(problem.jacobian_form)
        self.A.setOptionsPrefix(prefix + "jacobian_")
        # The matrix the preconditioner is built from: A, or for the multigrid the Jacobian
        # of the problem's preconditioner terms (Problem.forms.preconditioner).
        self.P = self.A
        if problem.forms.preconditioner is not None:
            self.P = dolfinx.fem.petsc.create_matrix(problem.forms.preconditioner)
            self.P.setOptionsPrefix(prefix + "preconditioner_")
        self._near_nullspace = None
        if spec.linear == "amg":
            self._near_nullspace = rigid_body_modes(problem.ctx.V)
            self.A.setNearNullSpace(self._near_nullspace)
            self.P.setNearNullSpace(self._near_nullspace)
        self.operator = self.A  # what the Krylov method applies; P preconditions it
        if self.krylov:
            self.operator = PETSc.Mat().createPython(self.A.getSizes(), JacobianAction(problem),
                                                     comm=comm)
            self.operator.setUp()
        self.b = dolfinx.fem.petsc.create_vector(problem.residual_form)
        self.x = dolfinx.fem.petsc.create_vector(problem.residual_form)

    def _make_snes(self) -> None:
        """The SNES under the solver's prefix, with this solver's callbacks."""
        self.snes = PETSc.SNES().create(self.problem.comm)
        self.snes.setOptionsPrefix(self.options.prefix)
        self.snes.setFunction(self._residual, self.b)
        self.snes.setJacobian(self._jacobian, self.operator, self.P)
        self.snes.setFromOptions()
        self.snes.getKSP().setFromOptions()
        self.snes.setMonitor(self._record_norm)
        self.snes.setConvergenceTest(self._converged)

    # --- callbacks -----------------------------------------------------------------------
    def _set_iterate(self, x):
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        x.copy(compat.petsc_vec(self.problem.v))
        self.problem.v.x.scatter_forward()

    def _residual(self, snes, x, b):
        start = timer.perf_counter()
        self.residual_evaluations += 1
        self._set_iterate(x)
        with b.localForm() as local:
            local.set(0.0)
        p = self.problem
        with np.errstate(all="ignore"):  # a diverging iterate is reported, not warned about
            p.before_residual()
        dolfinx.fem.petsc.assemble_vector(b, self.forms.residual)
        compat.apply_lifting(b, [self.forms.jacobian], [p.bcs], [x], -1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if p.volumetric is not None and p.bcs and p.volumetric.full is not None:
            p.volumetric.lift(b, x, p.bcs, -1.0)  # B-bar's cell-mean share of the lifting
        compat.set_bc(b, p.bcs, x, -1.0)
        self.assembly_seconds += timer.perf_counter() - start

    def _record_norm(self, snes, iteration, norm):
        self._norms.append(norm)

    # A reason of PETSc's for the stall test's stop; solve() names it DIVERGED_STALLED.
    _STALLED = PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT

    def _converged(self, snes, iteration, norms):
        """PETSc's default test (absolute, relative, divergence, iteration count), plus a
        stall: no residual 10% below the step's smallest in `solver.stall_iterations`
        iterations, or in a dynamic step outside continuation the smallest not halved in
        `solver.creep_iterations`. A step that fails on this problem does so by wandering
        (the line search finds no descent across a plastic or friction switch, the norm
        goes up and down for a hundred iterations or more) or by creeping (a few percent an
        iteration); the retry at dt / 2 starts sooner."""
        fnorm = norms[2]
        reasons = PETSc.SNES.ConvergedReason
        rtol, atol, _, max_it = snes.getTolerances()
        if iteration == 0:
            self._first_norm, self._best, self._stalled = fnorm, (fnorm, 0), False
            self._over_budget = False
            self._lowest = [fnorm]  # the smallest residual up to each iteration
        if not math.isfinite(fnorm):
            return reasons.DIVERGED_FNORM_NAN
        if fnorm < atol:
            return reasons.CONVERGED_FNORM_ABS
        if iteration == 0:
            return reasons.CONVERGED_ITERATING
        if fnorm <= rtol * self._first_norm:
            return reasons.CONVERGED_FNORM_RELATIVE
        if fnorm > self.divergence_factor * self._first_norm:
            return reasons.DIVERGED_DTOL
        if self.iteration_budget and iteration >= self.iteration_budget:
            self._over_budget = True
            return self._STALLED
        self._lowest.append(min(fnorm, self._lowest[-1]) if self._lowest else fnorm)
        creep = self.spec.creep_iterations
        if creep and self.dynamic and not self.continuing and len(self._lowest) > creep \
                and self._lowest[-1] > 0.5 * self._lowest[-1 - creep]:
            self._stalled = True
            return self._STALLED
        if fnorm < 0.9 * self._best[0]:
            self._best = (fnorm, iteration)
        elif self.spec.stall_iterations and \
                iteration - self._best[1] >= self.spec.stall_iterations:
            self._stalled = True
            return self._STALLED
        if iteration >= max_it:
            return reasons.DIVERGED_MAX_IT
        return reasons.CONVERGED_ITERATING

    def _wants_jacobian(self) -> bool:
        mode, norms = self.spec.jacobian, self._norms
        if mode == "newton" or self._newton_only or not self._have_jacobian \
                or self.continuing:
            return True
        dt = float(self.problem.ctx.dt.value)
        if abs(self._assembled_dt - dt) > 1e-6 * dt:
            return True  # the inertia term's 1/dt is in the matrix: another step length
        if mode == "frozen":
            return len(norms) <= 1  # the step's first iteration: at (v^n, s^n)
        # At a step's first iteration the matrix is the last step's: at its start v^n a
        # fresh one contracts by no more (docs/performance.md).
        return len(norms) >= 2 and norms[-1] > self.spec.refresh_ratio * norms[-2]

    def _jacobian(self, snes, x, A, P):
        """Assemble the Jacobian self.A and, for the multigrid, its preconditioning matrix
        self.P (the one SNES passes as P; A itself otherwise). A: the operator, self.A, or
        the exact action (`linear = "krylov"`) or PETSc's finite differences
        (`-snes_mf_operator`), both of which follow the current iterate x."""
        if A.handle not in (self.A.handle, P.handle):
            # sets the base point of -snes_mf_operator; a no-op for the exact action. Never
            # self.A: assembling it before its first values would compress its preallocated
            # pattern away, and the values assembled into it later would be dropped.
            A.assemble()
        assemble = self._wants_jacobian()
        if not (assemble or self.krylov):  # only the exact action reads a fresh tangent
            return
        start = timer.perf_counter()
        self._set_iterate(x)
        with np.errstate(all="ignore"):
            self.problem.before_jacobian()  # the tangent at x, which the action reads
        if not assemble:
            self.assembly_seconds += timer.perf_counter() - start
            return
        self._have_jacobian = True
        pairs = [(self.A, self.forms.jacobian)]
        if self.P is not self.A:
            pairs.append((self.P, self.forms.preconditioner))
        for matrix, form in pairs:
            matrix.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(matrix, form, self.problem.bcs)
            matrix.assemble()
            if self.problem.volumetric is not None:  # B-bar's cell-mean block
                self.problem.volumetric.add_to(matrix)
        self._assembled_dt = float(self.problem.ctx.dt.value)
        self.jacobian_assemblies += 1
        self.assembly_seconds += timer.perf_counter() - start
        if self._sor_on_finest_level:  # the multigrid's setup: solve time, not assembly
            ksp = self.snes.getKSP()
            ksp.setOperators(A, self.P)
            smooth_finest_level_by_sor(ksp)

    # --- one step ------------------------------------------------------------------------
    def solve(self, restart: bool = True) -> StepResult:
        """Solve the current step from the problem's predictor (v^n in dynamic scenes, the
        paper's initial iterate), or with `restart = False` from the last solve's result.

        With `solver.jacobian = "refresh"` an attempt that fails while it iterated on a kept
        factorisation is made again from the same start by Newton (a fresh Jacobian every
        iteration): a kept matrix can turn a step that Newton solves into a failure (its
        direction no descent across a switch), so a step is given up (and retried shorter)
        only where Newton from the same start fails too (unless the attempt was Newton's in
        all but a few iterations: fewer than REDO_KEPT_SHARE of them on a kept matrix). Both
        attempts count in the step's record (`newton_redo`)."""
        first = self._attempt(restart)
        # Iterations on a kept matrix: the step's first (on the last step's) and those after
        # a fast contraction. An attempt made almost wholly by fresh matrices is Newton's
        # already: redoing it doubles its cost for the same path (docs/performance.md).
        kept = first.iterations - first.jacobian_assemblies
        # An attempt stopped on its budget is not redone either: the budget is what the
        # step at the shorter dt costs.
        if first.converged or self.spec.jacobian != "refresh" or self.continuing \
                or first.reason == OVER_BUDGET \
                or kept < self.REDO_KEPT_SHARE * max(first.iterations, 1):
            return first
        self._newton_only = True
        try:
            again = self._attempt(restart=True)
            return dataclasses.replace(_combine(first, again), newton_redo=True)
        finally:
            self._newton_only = False

    # A failed attempt is redone by Newton when at least this share of its iterations ran
    # on a kept matrix.
    REDO_KEPT_SHARE = 0.25

    def _attempt(self, restart: bool) -> StepResult:
        p = self.problem
        start = timer.perf_counter()
        assemblies, factorisations = self.jacobian_assemblies, self.factorisations.count()
        evaluations = self.residual_evaluations
        assembly_start, return_map_start = self.assembly_seconds, p.return_map_seconds
        self._norms = []
        if restart:
            self._first_iterate(self.x)
            self._resolve_ties()
        self.snes.solve(None, self.x)
        reason = self.snes.getConvergedReason()
        residual = self.snes.getFunctionNorm()
        finite = math.isfinite(residual) and np.isfinite(self.x.norm())
        ksp_reason = self.snes.getKSP().getConvergedReason()
        if ksp_reason == PETSc.KSP.ConvergedReason.DIVERGED_MAX_IT and (
                self.krylov or self.spec.linear == "amg"):
            ksp_reason = 0  # an inexact Newton step; SNES's own test decides
        converged = reason > 0 and finite and ksp_reason >= 0
        self._set_iterate(self.x)
        name = _REASONS.get(reason, str(reason))
        if self._stalled and not converged:
            name = "DIVERGED_STALLED"
        if self._over_budget and not converged:
            name = OVER_BUDGET
        if not finite:
            name = "NON_FINITE"
        elif ksp_reason < 0:
            name = f"LINEAR_SOLVER_{ksp_reason}"
        return_map = p.return_map_seconds - return_map_start
        return StepResult(converged=converged, reason=name,
                          iterations=self.snes.getIterationNumber(), residual=residual,
                          linear_iterations=self.snes.getLinearSolveIterations(),
                          jacobian_assemblies=self.jacobian_assemblies - assemblies,
                          factorisations=self.factorisations.count() - factorisations,
                          seconds=timer.perf_counter() - start,
                          assembly_seconds=self.assembly_seconds - assembly_start - return_map,
                          return_map_seconds=return_map, norms=tuple(self._norms),
                          residual_evaluations=self.residual_evaluations - evaluations)

    # The artificial viscosity's path, as mu_c = 10^-e E dt (E dt: the elastic stress per
    # unit strain rate of one step): from e = 0 in steps of 2 (halved after a failed stage,
    # down to 1/4), to e = 4 (mu_c = 5e2 Pa s for the default fill), then mu_c = 0.
    CONTINUATION_START, CONTINUATION_STEP, CONTINUATION_LAST = 0.0, 2.0, 4.0
    CONTINUATION_MIN_STEP = 0.25
    CONTINUATION_MAX = 8.0  # the smallest viscosity tried before giving up, 1e-8 E dt
    # The stages' rounded friction corner: width 10^(-ROUNDING * e) of the limit (1, 0.32,
    # 0.1 on the path above); None: the sharp law in every stage (docs/performance.md).
    ROUNDING = 0.25

    def _first_iterate(self, x) -> None:
        """The step's first iterate (the problem's predictor) with the step's prescribed
        values on the Dirichlet dofs."""
        self.problem.predictor(x)
        compat.set_bc(x, self.problem.bcs)

    def starts_from_rest_on_unloaded_walls(self) -> bool:
        """Whether the step's first iterate is at rest with most of the friction walls' nodes
        at a tie (unloaded): the first step of a fill, of a body set down on a wall. A
        discharge from a filled bin starts at rest too, on loaded walls (collective)."""
        p = self.problem
        first = self.x.duplicate()
        try:
            self._first_iterate(first)
            if first.norm(PETSc.NormType.NORM_INFINITY) > 0:
                return False
            self._set_iterate(first)
        finally:
            first.destroy()
        counts = [wall.tie_counts() for wall in p.boundaries if hasattr(wall, "tie_counts")]
        ties, nodes = sum(c[0] for c in counts), sum(c[1] for c in counts)
        return nodes > 0 and ties > nodes / 2

    def solve_with_continuation(self) -> StepResult:
        """A step by homotopy in an artificial viscosity: the first step from rest onto
        unloaded walls, and the retry of any step that Newton failed.

        The residual gains `mu_c grad v : grad w` (all components, so that it also stiffens
        the volumetric collapse of points at the cohesionless apex). With mu_c = E dt every
        mechanism of the step (plastic flow, wall slip, a point leaving the apex) costs as
        much as an elastic strain and Newton converges from the predictor; each stage
        starts from the last converged one, with mu_c smaller by 10^CONTINUATION_STEP; a
        stage that fails is retried from the last converged state with half the step in
        the exponent. The last stage, mu_c = 0, solves the step's own equations, so the
        converged state is the one Newton would have reached."""
        p = self.problem
        scale = p.scene.material.E * float(p.ctx.dt.value)
        self.continuing = True
        self.forms = p.continuation_forms()
        # The matrix-free action knows nothing of the continuation term: the stages solve
        # with the assembled Jacobian, which is assembled every iteration meanwhile.
        self.snes.setJacobian(self._jacobian, self.A, self.P)
        rtol, atol, stol, max_it = self.snes.getTolerances()
        try:
            totals, result = self._continuation_stages(scale, rtol)
        finally:
            self.snes.setTolerances(rtol=rtol, atol=atol, stol=stol, max_it=max_it)
            self.snes.setJacobian(self._jacobian, self.operator, self.P)
            self.continuing = False
            p.continuation_viscosity.value = 0.0
            p.friction_smoothing.value = 0.0
            self.forms = p.forms
        return dataclasses.replace(totals, converged=result.converged, reason=result.reason,
                                   residual=result.residual)

    def _continuation_stages(self, scale: float, rtol: float):
        """solve_with_continuation's stages, mu_c = 10^-e `scale` (E dt), each from the last
        converged one; the record of them all and the last stage's (`rtol`: the step's)."""
        p = self.problem
        totals, result = None, None
        converged_x = None
        exponent, step = self.CONTINUATION_START, self.CONTINUATION_STEP
        last = self.CONTINUATION_LAST
        accepted = None  # the exponent of the last converged stage
        try:
            while True:
                final = exponent > last
                p.continuation_viscosity.value = 0.0 if final else 10.0 ** -exponent * scale
                p.friction_smoothing.value = 0.0 if final or self.ROUNDING is None \
                    else 10.0 ** (-self.ROUNDING * exponent)
                if final:
                    self.forms = p.forms
                # An intermediate stage only has to bring the next one into Newton's
                # basin: three digits of its own residual; the last stage all of them.
                self.snes.setTolerances(rtol=rtol if final else max(rtol, 1e-3))
                if converged_x is not None:
                    converged_x.copy(self.x)
                result = self.solve(restart=totals is None)
                totals = result if totals is None else _combine(totals, result)
                if result.converged:
                    if final:
                        break
                    accepted = exponent
                    converged_x = converged_x or self.x.duplicate()
                    self.x.copy(converged_x)
                    exponent += step
                    continue
                if accepted is None:
                    break  # the most viscous stage failed: nothing to continue from
                if final:
                    # The jump to mu_c = 0 failed: go on towards it first.
                    if last >= self.CONTINUATION_MAX:
                        break
                    last = accepted + self.CONTINUATION_STEP
                    self.forms = p.continuation_forms()
                else:
                    step /= 2
                    if step < self.CONTINUATION_MIN_STEP:
                        break
                exponent = accepted + step
        finally:
            if converged_x is not None:
                converged_x.destroy()
        return totals, result

    def _resolve_ties(self) -> None:
        """Pick the friction branch at the walls' ties from an elastic predictor.

        Where a wall is unloaded and at rest (the first step of a fill, a body set down on
        a wall) the friction return has no derivative (walls.FrictionWall). One linear
        solve from the step's first iterate with every tie on the stick branch (the
        elastic predictor, as the bulk's return map is elastic at f = 0) shows which ties
        the load makes slide and in which direction; Newton then starts from the same first
        iterate with those branches. Costs one extra assembly and solve, in such steps only.
        """
        walls = [b for b in self.problem.boundaries if hasattr(b, "choose_tie_branches")]
        self._set_iterate(self.x)
        for wall in walls:
            wall.mark_ties()
            wall.choose_tie_branches(predicted=False)
        # Only a step from rest onto unloaded walls needs it: elsewhere a tie is a node at
        # the edge of the contact (a free surface's corner) whose stick branch is right.
        if not self.starts_from_rest_on_unloaded_walls():
            return
        # The multigrid solves with the step's own Krylov method (an LU is what it is
        # there to avoid); otherwise an LU of its own.
        multigrid = self.spec.linear == "amg"
        if self._predictor is None and not multigrid:
            self._predictor = PETSc.KSP().create(self.problem.comm)
            self._predictor.setOptionsPrefix(self.options.prefix + "predictor_")
            self._predictor.setType("preonly")
            self._predictor.setOperators(self.A)
            direct_lu(self._predictor.getPC())
        residual, correction = self.b.duplicate(), self.x.duplicate()
        try:
            self._residual(self.snes, self.x, residual)
            self._have_jacobian = False  # assemble at this iterate, in every mode
            self._norms = []
            self._jacobian(self.snes, self.x, self.A, self.P)
            predictor = self.snes.getKSP() if multigrid else self._predictor
            predictor.setOperators(self.A, self.P)
            predictor.solve(residual, correction)
            predicted = self.x.copy()
            predicted.axpy(-1.0, correction)
            if predictor.getConvergedReason() >= 0 and np.isfinite(predicted.norm()):
                self._set_iterate(predicted)
                for wall in walls:
                    wall.choose_tie_branches(predicted=True)
            predicted.destroy()
        finally:
            residual.destroy()
            correction.destroy()
            self._set_iterate(self.x)
            self._have_jacobian = False  # SNES's first iteration assembles with the branches

    def forget_matrix(self) -> None:
        """The next iteration assembles and factors the Jacobian, whatever the mode."""
        self._have_jacobian = False

    def unused_user_options(self) -> list[str]:
        """The `solver.petsc` options that no PETSc object of this solver has read (after
        a solve: a misspelt name, or one for a type not in use); [] where PETSc cannot
        tell."""
        left = set(compat.unused_petsc_options() or ())
        user = parse_petsc_options(self.spec.petsc)
        return [key for key in user if self.options.prefix + key in left]

    def diagnose(self) -> str:
        """Where the last iterate's residual sits (residual_by_region): a line for a failed
        step's message, since what to change starts from where it fails."""
        p = self.problem
        residual = self.b.duplicate()
        self._residual(self.snes, self.x, residual)
        owned = p.ctx.V.dofmap.index_map.size_local
        nodal = residual.array_r.reshape(-1, p.mesh.geometry.dim)[:owned]
        squared = np.einsum("ij,ij->i", nodal, nodal)
        residual.destroy()
        return residual_by_region(p, squared)

    def destroy(self):
        if self._predictor is not None:
            self._predictor.destroy()
        if self.operator is not self.A:
            self.operator.destroy()
        if self.P is not self.A:
            self.P.destroy()
        for obj in (self.snes, self.A, self.b, self.x):
            obj.destroy()
        if self._near_nullspace is not None:
            self._near_nullspace.destroy()
        self.options.clear()



def residual_by_region(problem, squared) -> str:
    """The residual's share on each boundary's nodes and in the interior, and the node that
    carries the most, with its coordinates; `squared`: the squared residual of each owned
    node (collective)."""
    p = problem
    comm = p.comm
    owned = p.ctx.V.dofmap.index_map.size_local
    total = comm.allreduce(float(squared.sum()))
    if not total > 0 or not math.isfinite(total):
        return "the residual is not finite" if not math.isfinite(total) else ""
    region = np.full(owned, "interior", dtype=object)
    for boundary in p.boundaries:
        nodes = boundary.owned_nodes()
        region[nodes] = boundary.name
    shares = {}
    for name in [b.name for b in p.boundaries] + ["interior"]:
        shares[name] = comm.allreduce(float(squared[region == name].sum())) / total
    worst = int(np.argmax(squared)) if owned else 0
    local = (float(squared[worst]) if owned else -1.0, comm.rank)
    value, rank = comm.allreduce(local, op=MPI.MAXLOC)
    gdim = p.mesh.geometry.dim
    where = p.ctx.V.tabulate_dof_coordinates()[worst] if comm.rank == rank else None
    where = comm.bcast(None if where is None else (
        [float(c) for c in where[:gdim]], region[worst]), root=rank)
    ranked = sorted(shares.items(), key=lambda item: -item[1])
    parts = ", ".join(f"{name} {share:.0%}" for name, share in ranked if share >= 0.005)
    axes = ", ".join("xyz"[:gdim])
    point = ", ".join(f"{c:.3g}" for c in where[0])
    return (f"residual by region: {parts}; largest at ({axes}) = ({point}) m "
            f"({where[1]}, {math.sqrt(value):.2e} N)")

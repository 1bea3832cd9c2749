"""PETSc SNES for one backward-Euler step, step control, and the time loop that drives them.

`solver.jacobian` picks how often the Jacobian matrix is assembled (and LU-factored):
"frozen" is the paper's quasi-Newton iteration (eq. 28: once per step, at the step's first
iterate), "newton" every iteration, "refresh" when convergence slows. `solver.linear` picks
what an iteration solves with that factorisation: "direct" applies it alone (with "frozen",
the chord iteration of eq. 28: every further iteration is one back-solve); "krylov" runs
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

from hopper_fenicsx.platform import compat
from hopper_fenicsx.errors import SceneError, SolverError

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


def line_search_for(problem) -> str:
    """`solver.line_search`, with "auto" resolved: the critical-point search ("cp") for the
    dynamic steps that carry the dynamic step viscosity (steps longer than the paper's),
    backtracking ("bt") everywhere else. Measured on the gate opening (t <= 0.04 s) at
    dt = 0.005, 0.01, 0.02: bt took 11.6, 14.0, 20.5 iterations a step on Debian 12 and
    25.5 at dt = 0.02 on Debian 13 (its first step 35); cp took 6.9, 8.0, 10.0 (Debian
    12) and 6.8, 8.3, 10.5 (Debian 13); l2 10.8 and 14 at 0.01 and 0.02. At the paper's
    dt there is no such term and bt stays: the default discharge's measurements and the
    fills' were made with it."""
    chosen = problem.scene.solver.line_search
    if chosen != "auto":
        return chosen
    dynamic = not problem.scene.loading.quasi_static
    return "cp" if dynamic and problem.plan.needed("step_viscosity") else "bt"


def describe(problem) -> list[str]:
    """The solver pieces a run of `problem` uses, a line each (run.py --explain)."""
    spec, scene = problem.scene.solver, problem.scene
    modes = {"newton": "Newton: the exact Jacobian, assembled and LU-factored (MUMPS) every "
             "iteration", "frozen": "quasi-Newton: the Jacobian assembled and factored once "
             "a step, at its first iterate (the paper's eq. 28)",
             "refresh": "modified Newton: the Jacobian and its LU kept across iterations and "
             f"steps while each iteration takes the residual below {spec.refresh_ratio:g} of "
             "the one before, reassembled otherwise; an attempt failed on a kept one is "
             "redone by Newton"}
    from hopper_fenicsx.platform.blas import in_use
    linear_algebra = in_use()
    threads = linear_algebra["threads"]
    lines = [f"SNES newtonls, {modes[spec.jacobian]}",
             f"BLAS: {linear_algebra['kind']} ({linear_algebra['blas']}"
             + (f", {threads} thread(s))" if threads else ")")]
    if spec.linear != "amg":
        lines.append("LU: MUMPS, " + ", ".join(f"ICNTL({k}) = {v}" for k, v in
                                               MUMPS_ICNTL.items()) + " (no scaling)")
    if spec.linear == "krylov" and spec.jacobian != "newton":
        lines.append("GMRES on the exact Jacobian (matrix-free), preconditioned by that LU")
    if spec.linear == "amg":
        lines.append(f"no LU: GMRES on the assembled matrix, preconditioned by algebraic "
                     f"multigrid ({amg_preconditioner()}, the rigid-body modes as "
                     "near-nullspace); the factorisations counted are its coarsest level's")
    chosen = line_search_for(problem)
    why = "" if spec.line_search != "auto" else (
        " (auto: the dynamic step viscosity's steps)" if chosen == "cp" else " (auto)")
    stall = (f", a stall after {spec.stall_iterations} without a residual 10% below the "
             "best" if spec.stall_iterations else "")
    if spec.creep_iterations and not scene.loading.quasi_static:
        stall += f" or {spec.creep_iterations} without halving it"
    lines.append(f"line search {chosen}{why}; rtol {spec.rtol:g}, atol {spec.atol:g} of the "
                 f"weight, at most {spec.max_iterations} iterations{stall}")
    lines.append(f"tangent: {spec.tangent}" if problem.material.needs_return_map
                 else "tangent: the elastic stiffness (no return map)")
    if any(hasattr(b, "tie_counts") for b in problem.boundaries):
        lines.append("a step from rest onto unloaded friction walls: an elastic predictor "
                     "picks the friction branches, then continuation")
    lines.append("a failed step: " + ("continuation in an artificial viscosity, then half "
                                      "the step" if scene.loading.quasi_static else
                                      "half the step, continuation at the floor"))
    if not scene.loading.quasi_static and scene.time.max_cfl > 0:
        lines.append(f"dt capped at stress-convection CFL {scene.time.max_cfl:g}")
    if scene.time.error_estimate:
        lines.append(f"a companion run at dt = {2 * scene.time.dt:g} s for the time-error "
                     "estimate")
    return lines


# MUMPS's integer controls for every LU of the project (the step solver's, the tie
# predictor's, the benchmarks' floor). ICNTL(8) = 0: no row and column scaling before the
# factorisation. The default (7, simultaneous iterative scaling) takes 15-20% of a numeric
# factorisation at 9322 dofs on 2 ranks (interleaved, medians of 41: 18.3 against 15.1 ms;
# 27.7 against 24.7 on one rank; 86 against 73 ms at 36410, 465 against 426 at 143874) and
# gives nothing back here: the back-solve's residual is the same (1.3e-13 against 1.5e-13
# of the right-hand side), with no off-diagonal or delayed pivots either way. The matrix's
# rows are already of one scale (elasticity times dt, the mass over dt, Dirichlet rows
# identity, which the threshold pivoting takes as they come).
MUMPS_ICNTL = {8: 0}


def direct_lu(pc) -> None:
    """Make `pc` (its operators set) the project's LU: MUMPS with MUMPS_ICNTL, for a KSP
    outside the step solver's options database (the tie predictor, the benchmarks)."""
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    pc.setFactorSetUpSolverType()
    factor = pc.getFactorMatrix()
    for key, value in MUMPS_ICNTL.items():
        factor.setMumpsIcntl(key, value)


def _options(spec, force_scale: float = 1.0, line_search: str | None = None) -> dict:
    """The SNES/KSP/PC options of a step solver: the spec's defaults, then `solver.petsc`
    (SceneError naming solver.petsc if it does not parse). `line_search`: the resolved
    type (line_search_for); by default the spec's, "auto" taken as "bt"."""
    if line_search is None:
        line_search = "bt" if spec.line_search == "auto" else spec.line_search
    defaults = {
        "snes_type": "newtonls", "snes_linesearch_type": line_search,
        "snes_max_it": spec.max_iterations, "snes_rtol": spec.rtol,
        "snes_atol": spec.atol * force_scale, "snes_stol": 0.0,
        "snes_divergence_tolerance": spec.divergence_factor,
        "ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps",
        **{f"mat_mumps_icntl_{k}": v for k, v in MUMPS_ICNTL.items()},
    }
    # With a Jacobian reassembled every iteration the factorisation is the current
    # Jacobian (up to the tangent floor): a Krylov method on top has nothing to add.
    if spec.linear == "krylov" and spec.jacobian != "newton":
        # Inexact Newton: a Krylov solve that stops short still gives a descent
        # direction, so SNES carries on rather than counting it as a failure.
        defaults.update({"ksp_type": "gmres", "ksp_pc_side": "right",
                         "ksp_rtol": 1e-2, "ksp_max_it": 100, "ksp_gmres_restart": 100,
                         "snes_max_linear_solve_fail": spec.max_iterations + 1})
    if spec.linear == "amg":
        # GMRES to 1e-6 (an inexact Newton step beyond 200 iterations; SNES's own test
        # decides). Trilinos ML where this PETSc has it (Debian 12), else GAMG: on the
        # discharge at mesh 0.1 (5 steps, 28 Newton iterations) ML took 539 GMRES iterations,
        # GAMG 2885 with its defaults and 1759 with Chebyshev/Jacobi smoothing (the best of
        # its thresholds, smoothers and graph squaring tried), hypre BoomerAMG 1820 at a
        # higher cost each.
        amg = amg_preconditioner()
        defaults.update({"ksp_type": "gmres", "ksp_pc_side": "right", "ksp_rtol": 1e-6,
                         "ksp_max_it": 200, "ksp_gmres_restart": 200, "pc_type": amg,
                         "snes_max_linear_solve_fail": spec.max_iterations + 1})
        if amg == "gamg":
            defaults.update({"pc_gamg_reuse_interpolation": "true",
                             "mg_levels_ksp_type": "chebyshev", "mg_levels_pc_type": "jacobi"})
        del defaults["pc_factor_mat_solver_type"]
        for k in MUMPS_ICNTL:
            del defaults[f"mat_mumps_icntl_{k}"]
    try:
        user = parse_petsc_options(spec.petsc)
    except ValueError as err:
        raise SceneError("solver.petsc", str(err)) from None
    return {**defaults, **user}


class _PrefixedOptions:
    """Options in PETSc's global database under a prefix of their own, removed by clear():
    a solver's settings never leak into the next solver made in the same process."""

    _count = 0  # every rank makes its solvers in the same order, so prefixes agree

    def __init__(self, values: dict):
        _PrefixedOptions._count += 1
        self.prefix = f"{OPTIONS_PREFIX}{_PrefixedOptions._count}_"
        self.database = PETSc.Options()
        self.keys = [self.prefix + key for key in values]
        for key, value in values.items():
            self.database[self.prefix + key] = "" if value is None else value

    def clear(self) -> None:
        for key in self.keys:
            self.database.delValue(key)
        self.keys = []


def check_petsc_options(spec) -> None:
    """Before any output: SceneError naming the first `solver.petsc` option that PETSc
    refuses (an unknown SNES, KSP, PC or line search type, a malformed value). The
    options are tried one at a time on a throwaway solver, which is then destroyed."""
    _options(spec)  # SceneError if solver.petsc does not parse
    base = _options(dataclasses.replace(spec, petsc=""))
    user = list(parse_petsc_options(spec.petsc).items())
    for count in range(len(user) + 1):
        options = _PrefixedOptions({**base, **dict(user[:count])})
        snes = PETSc.SNES().create(PETSc.COMM_SELF)
        PETSc.Sys.pushErrorHandler("ignore")  # the error becomes one line, not a report
        try:
            snes.setOptionsPrefix(options.prefix)
            snes.setFromOptions()
            snes.getKSP().setFromOptions()
            snes.getKSP().getPC().setFromOptions()
        except PETSc.Error as err:
            if count == 0:
                raise SceneError("solver", f"PETSc refuses the solver settings (error "
                                 f"{err.ierr})") from None
            key, value = user[count - 1]
            shown = f"-{key}" + ("" if value is None else f" {value}")
            raise SceneError("solver.petsc", f"PETSc refuses '{shown}' (error {err.ierr}: "
                             "an unknown type or a malformed value)") from None
        finally:
            PETSc.Sys.popErrorHandler()
            snes.destroy()
            options.clear()


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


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


class _FactorisationCounter:
    """Numeric LU/Cholesky factorisations, as PETSc's own log counts them."""

    def __init__(self):
        PETSc.Log.begin()
        self.events = [PETSc.Log.Event(name) for name in ("MatLUFactorNum", "MatCholFctrNum")]
        self._base = self._total()

    def _total(self) -> int:
        return sum(int(e.getPerfInfo()["count"]) for e in self.events)

    def count(self) -> int:
        """Factorisations since this counter was made (an earlier solver's do not count)."""
        return self._total() - self._base


def amg_preconditioner() -> str:
    """The algebraic multigrid `solver.linear = "amg"` uses: "ml" where PETSc was built
    with Trilinos ML, else PETSc's own "gamg"."""
    return "ml" if PETSc.Sys.hasExternalPackage("ml") else "gamg"


def rigid_body_modes(V) -> PETSc.NullSpace:
    """The plane rigid motions (two translations, the rotation about the origin) as
    orthonormal vectors of V: what an elasticity-like operator's smallest eigenvectors look
    like, which algebraic multigrid needs to build its coarse spaces."""
    index_map, bs = V.dofmap.index_map, V.dofmap.index_map_bs
    owned = index_map.size_local
    x = V.tabulate_dof_coordinates()[:owned]
    modes = []
    for k in range(3):
        values = np.zeros((owned, bs))
        if k < 2:
            values[:, k] = 1.0
        else:
            values[:, 0], values[:, 1] = -x[:, 1], x[:, 0]
        vec = PETSc.Vec().createMPI((owned * bs, PETSc.DECIDE), bsize=bs,
                                    comm=V.mesh.comm)
        vec.array[:] = values.ravel()  # a copy: the vector owns its memory
        modes.append(vec)
    # Gram-Schmidt: NullSpace wants orthonormal vectors
    for i, vec in enumerate(modes):
        for other in modes[:i]:
            vec.axpy(-vec.dot(other), other)
        vec.normalize()
    space = PETSc.NullSpace().create(vectors=modes, comm=V.mesh.comm)
    for vec in modes:
        vec.destroy()
    return space


class JacobianAction:
    """The current iterate's Jacobian as a matrix-free PETSc operator (a python Mat context).

    y = J x is assembled from the linearised form's action, at a vector assembly's cost and
    without a matrix: the Krylov iterations of `solver.linear = "krylov"` apply the exact
    Jacobian while the preconditioner keeps the step's frozen factorisation. Dirichlet dofs
    act as identity rows and columns, as in the assembled matrix.
    """

    def __init__(self, problem):
        self.direction = dolfinx.fem.Function(problem.ctx.V)
        self.form = problem.jacobian_action_form(self.direction)
        owned = [bc.dof_indices() for bc in problem.bcs]
        self.fixed = np.unique(np.concatenate(
            [dofs[:first_ghost] for dofs, first_ghost in owned] or [np.zeros(0, np.int32)]))

    def mult(self, mat, x, y):
        direction = compat.petsc_vec(self.direction)
        x.copy(direction)
        direction.array_w[self.fixed] = 0.0
        self.direction.x.scatter_forward()
        with y.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(y, self.form)
        y.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        y.array_w[self.fixed] = x.array_r[self.fixed]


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
    """

    def __init__(self, problem, force_scale: float):
        self.problem = problem
        self.spec = spec = problem.scene.solver
        comm = problem.comm
        self.jacobian_assemblies = 0
        self.residual_evaluations = 0
        self.assembly_seconds = 0.0
        self.factorisations = _FactorisationCounter()

        # SNES asks for a Jacobian every iteration; `_jacobian` decides whether to assemble
        # one. A matrix left untouched keeps its PETSc state, so the LU factors are reused.
        self.krylov = spec.linear == "krylov" and spec.jacobian != "newton"
        self.line_search = line_search_for(problem)
        values = _options(spec, force_scale, self.line_search)
        self.options = _PrefixedOptions(values)
        self.divergence_factor = float(values["snes_divergence_tolerance"])
        prefix = self.options.prefix

        self.A = dolfinx.fem.petsc.create_matrix(problem.jacobian_form)
        self.A.setOptionsPrefix(prefix + "jacobian_")
        self._near_nullspace = None
        if spec.linear == "amg":
            self._near_nullspace = rigid_body_modes(problem.ctx.V)
            self.A.setNearNullSpace(self._near_nullspace)
        self.operator = self.A  # what the Krylov method applies; A preconditions it
        if self.krylov:
            self.operator = PETSc.Mat().createPython(self.A.getSizes(), JacobianAction(problem),
                                                     comm=comm)
            self.operator.setUp()
        self.b = dolfinx.fem.petsc.create_vector(problem.residual_form)
        self.x = dolfinx.fem.petsc.create_vector(problem.residual_form)
        self.snes = PETSc.SNES().create(comm)
        self.snes.setOptionsPrefix(prefix)
        self.snes.setFunction(self._residual, self.b)
        self.snes.setJacobian(self._jacobian, self.operator, self.A)
        self.snes.setFromOptions()
        self.snes.getKSP().setFromOptions()
        self.snes.setMonitor(self._record_norm)
        self.snes.setConvergenceTest(self._converged)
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
        self.residual_form, self.jacobian_form = problem.residual_form, problem.jacobian_form
        self.continuing = False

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
        dolfinx.fem.petsc.assemble_vector(b, self.residual_form)
        compat.apply_lifting(b, [self.jacobian_form], [p.bcs], [x], -1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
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
        # fresh one contracts by no more (0.1-0.6) on the discharge.
        return len(norms) >= 2 and norms[-1] > self.spec.refresh_ratio * norms[-2]

    def _jacobian(self, snes, x, A, P):
        """P: the assembled Jacobian (factorised). A: the operator, P itself, or the exact
        action (`linear = "krylov"`) or PETSc's finite differences (`-snes_mf_operator`),
        both of which follow the current iterate x."""
        if A.handle != P.handle:
            A.assemble()  # sets the base point of -snes_mf_operator; a no-op for ours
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
        P.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(P, self.jacobian_form, self.problem.bcs)
        P.assemble()
        self._assembled_dt = float(self.problem.ctx.dt.value)
        self.jacobian_assemblies += 1
        self.assembly_seconds += timer.perf_counter() - start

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
        # already: redoing it doubles its cost for the same path (a creeping fill step at
        # mesh 0.035 ran 200 iterations, 199 of them fresh, and then 200 again).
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
        totals, result = None, None
        self.continuing = True
        self.residual_form, self.jacobian_form = p.continuation_forms()
        # The matrix-free action knows nothing of the continuation term: the stages solve
        # with the assembled Jacobian, which is assembled every iteration meanwhile.
        self.snes.setJacobian(self._jacobian, self.A, self.A)
        rtol, atol, stol, max_it = self.snes.getTolerances()
        converged_x = None
        exponent, step = self.CONTINUATION_START, self.CONTINUATION_STEP
        last = self.CONTINUATION_LAST
        accepted = None  # the exponent of the last converged stage
        try:
            while True:
                final = exponent > last
                p.continuation_viscosity.value = 0.0 if final else 10.0 ** -exponent * scale
                if final:
                    self.residual_form = p.residual_form
                    self.jacobian_form = p.jacobian_form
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
                    self.residual_form, self.jacobian_form = p.continuation_forms()
                else:
                    step /= 2
                    if step < self.CONTINUATION_MIN_STEP:
                        break
                exponent = accepted + step
        finally:
            self.snes.setTolerances(rtol=rtol, atol=atol, stol=stol, max_it=max_it)
            self.snes.setJacobian(self._jacobian, self.operator, self.A)
            self.continuing = False
            p.continuation_viscosity.value = 0.0
            self.residual_form, self.jacobian_form = p.residual_form, p.jacobian_form
            if converged_x is not None:
                converged_x.destroy()
        return dataclasses.replace(totals, converged=result.converged, reason=result.reason,
                                   residual=result.residual)

    def _resolve_ties(self) -> None:
        """Pick the friction branch at the walls' ties from an elastic predictor.

        Where a wall is unloaded and at rest (the first step of a fill, a body set down on
        a wall) the friction return has no derivative (boundaries.FrictionWall). One linear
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
        if self._predictor is None:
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
            self._jacobian(self.snes, self.x, self.A, self.A)
            self._predictor.setOperators(self.A)
            self._predictor.solve(residual, correction)
            predicted = self.x.copy()
            predicted.axpy(-1.0, correction)
            if self._predictor.getConvergedReason() >= 0 and np.isfinite(predicted.norm()):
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
        user = parse_petsc_options(self.problem.scene.solver.petsc)
        return [key for key in user if self.options.prefix + key in left]

    def diagnose(self) -> str:
        """Where the last iterate's residual sits: its share on each boundary's nodes and in
        the interior, and the node that carries the most, with its coordinates (a line for
        a failed step's message: what to change starts from where it fails)."""
        p = self.problem
        comm = p.comm
        residual = self.b.duplicate()
        self._residual(self.snes, self.x, residual)
        owned = p.ctx.V.dofmap.index_map.size_local
        nodal = residual.array_r.reshape(-1, 2)[:owned]
        squared = np.einsum("ij,ij->i", nodal, nodal)
        residual.destroy()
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
        where = p.ctx.V.tabulate_dof_coordinates()[worst] if comm.rank == rank else None
        where = comm.bcast(None if where is None else (float(where[0]), float(where[1]),
                                                        region[worst]), root=rank)
        ranked = sorted(shares.items(), key=lambda item: -item[1])
        parts = ", ".join(f"{name} {share:.0%}" for name, share in ranked if share >= 0.005)
        return (f"residual by region: {parts}; largest at (x, y) = ({where[0]:.3g}, "
                f"{where[1]:.3g}) m ({where[2]}, {math.sqrt(value):.2e} N)")

    def destroy(self):
        if self._predictor is not None:
            self._predictor.destroy()
        if self.operator is not self.A:
            self.operator.destroy()
        for obj in (self.snes, self.A, self.b, self.x):
            obj.destroy()
        if self._near_nullspace is not None:
            self._near_nullspace.destroy()
        self.options.clear()


class TimeStepper:
    """Step sizes: the scene's dt, landing on output times, halved after a failed step
    (down to `time.dt_min`), doubled back after `time.grow_after` good steps (twice as many
    after each doubling that failed at once, until the full dt holds again), and capped by
    the stress convection's Courant number if `time.max_cfl` is set.

    A step that doubled dt back gets an iteration budget (`iteration_budget`): the two
    steps at the shorter dt that it replaces take about twice the last step's iterations,
    so an attempt that has not converged in that many already costs more than they would;
    it is stopped and halved like a failure. In the gate opening at mesh 0.0125 (2 ranks,
    to 0.04 s) the doubled steps that failed ran 82 and 84 iterations before the stall or
    creep test stopped them, after steps of 7 and 9 at dt / 2; with the budget 12 and 10.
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
        doubled back doubles the wait before the next doubling (a gate opening at mesh
        0.0125 failed at dt every 4 steps at dt / 2, 17 s an attempt)."""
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
    when the log is silenced: `solver.petsc` options no PETSc object read. A step that fails (no convergence, a non-finite value, a failed
    linear solve) is retried from the same committed state with half the step; SolverError
    once dt is at its floor.
    """
    scene = problem.scene
    stepper = TimeStepper(scene.time, scene.output.times)
    full_weight = scene.material.rho * scene.loading.gravity * problem.assemble_total(
        1.0 * problem.ctx.dx)
    solver = StepSolver(problem, force_scale=max(full_weight, scene.material.E * 1e-6))
    history, start, t, step, retries = [], timer.perf_counter(), 0.0, 0, 0
    continuation = False  # this step goes by continuation (see the retries below)
    pending_outputs = sorted(scene.output.times)
    if resume is not None:
        history = [dict(row, norms=tuple(row["norms"])) for row in resume["history"]]
        t, step, retries = resume["t"], resume["step"], resume["retries"]
        stepper.dt, stepper.good_steps = resume["dt"], resume["good_steps"]
        stepper.wait = resume.get("grow_wait", stepper.wait)
        stepper.just_grew = resume.get("just_grew", False)
        accepted = [row for row in history if row["converged"]]
        stepper.last_iterations = accepted[-1]["iterations"] if accepted else 0
        pending_outputs = [x for x in pending_outputs if x > t + 1e-9 * stepper.dt]

    def loop_state() -> dict:
        return {"t": t, "step": step, "retries": retries, "dt": stepper.dt,
                "good_steps": stepper.good_steps, "grow_wait": stepper.wait,
                "just_grew": stepper.just_grew,
                "history": [dict(row, norms=list(row["norms"])) for row in history]}

    try:
        while not stepper.finished(t):
            dt = stepper.propose(t, problem.convection_cfl_per_second())
            problem.set_time(t + dt, dt)
            # A step from rest onto unloaded walls (the stress-free state at the apex of a
            # cohesionless cone, friction without a derivative) goes by continuation at once.
            continuation = continuation or solver.starts_from_rest_on_unloaded_walls()
            solver.iteration_budget = 0 if continuation else stepper.iteration_budget()
            result = solver.solve_with_continuation() if continuation else solver.solve()
            row = {"step": step + 1, "time": t + dt, "dt": dt,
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
            history.append(row)
            if not result.converged:
                retries += 1
                where = (f"step {step + 1} (t = {t + dt:.6g} s, dt = {dt:.3g} s) did not "
                         f"converge: {result.reason} after {result.iterations} iterations, "
                         f"residual {result.residual:.3e} ({solver.diagnose()})")
                # Quasi-static: the same step again by continuation first (a smaller step
                # of a homogeneous problem, like the first step of a fill, is no easier);
                # dynamic: half the step first (its predictor v^n gets closer), and
                # continuation only at the floor. Continuation changes the path, not the
                # answer.
                # A doubled step over its budget goes back to the shorter dt at once.
                at_floor = dt <= scene.time.dt_floor * (1 + 1e-9)
                over_budget = result.reason == OVER_BUDGET
                if not continuation and not over_budget and (
                        scene.loading.quasi_static or at_floor):
                    continuation = True
                    log(f"{where}; retrying by continuation in an artificial viscosity")
                    continue
                continuation = continuation and scene.loading.quasi_static
                if not stepper.rejected(dt):
                    norms = ", ".join(f"{n:.2e}" for n in result.norms[-6:])
                    error = SolverError(f"{where}; dt reached its floor "
                                        f"{scene.time.dt_floor:.3g} s after {retries} retries; "
                                        f"last residuals {norms}")
                    error.history, error.last_good_time = history, t
                    raise error
                log(f"{where}; retrying with dt = {stepper.dt:.3g} s")
                continue
            continuation = False
            if step == 0 and scene.solver.petsc:
                unused = solver.unused_user_options()
                if unused:
                    (warn or log)(f"solver.petsc: {' '.join('-' + key for key in unused)} not used by "
                        "any PETSc object of this run (misspelt, or for a type not in use)")
            problem.commit()
            step, t = step + 1, t + dt
            stepper.accepted(result.iterations)
            row.update(problem.step_quantities())
            if on_step is not None:
                on_step(t)
            if progress is not None:
                progress.update(t, step, retries)
            due = scene.output.every and step % scene.output.every == 0
            while pending_outputs and pending_outputs[0] <= t + 1e-9 * dt:
                pending_outputs.pop(0)
                due = True
            if on_output is not None and (due or stepper.finished(t)):
                on_output(t)
            every = scene.output.checkpoint_every
            signal_number = stop_requested() if stop_requested is not None else 0
            if on_checkpoint is not None and (due or stepper.finished(t) or signal_number
                                              or (every and step % every == 0)):
                on_checkpoint(loop_state())
                # A run resumed from here starts without a kept matrix; so does this one,
                # and both take the same path (a resumed run equals the uninterrupted one).
                solver.forget_matrix()
            if signal_number and not stepper.finished(t):
                stop = Interrupted(t, step, signal_number)
                stop.history = history
                raise stop
    finally:
        assemblies = solver.jacobian_assemblies
        factorisations = solver.factorisations.count()
        solver.destroy()
    converged = [h for h in history if h["converged"]]
    return RunRecord(history=history, runtime_s=timer.perf_counter() - start,
                     jacobian_assemblies=assemblies, factorisations=factorisations,
                     iterations=sum(h["iterations"] for h in converged), retries=retries,
                     steps=len(converged))

"""The step solver's PETSc options: `solver.petsc` parsed, the SNES/KSP/PC defaults of a
spec merged with it and checked against PETSc before a run, each solver's options kept
under a prefix of its own, the line search "auto" resolved, and the solver pieces of a
run described a line each (run.py --explain)."""
from __future__ import annotations

import dataclasses

from petsc4py import PETSc

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.numerics.linear import MUMPS_ICNTL, amg_preconditioner

OPTIONS_PREFIX = "hopper_"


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


def line_search_for(spec, problem) -> str:
    """`spec.line_search` (the scene's SolverSpec) for a run of `problem`, with "auto"
    resolved: the critical-point search ("cp") for the dynamic steps that carry the dynamic
    step viscosity (steps longer than the paper's, where cp takes fewer iterations a step:
    docs/performance.md), backtracking ("bt") everywhere else."""
    chosen = spec.line_search
    if chosen != "auto":
        return chosen
    dynamic = not problem.scene.loading.quasi_static
    return "cp" if dynamic and problem.plan.needed("step_viscosity") else "bt"


def describe(problem, spec) -> list[str]:
    """The solver pieces a run of `problem` with `spec` (the scene's SolverSpec) uses, a
    line each (run.py --explain)."""
    scene = problem.scene
    multigrid = spec.linear == "amg"
    made = ("assembled and its multigrid built" if multigrid
            else "assembled and LU-factored (MUMPS)")
    kept = "its multigrid" if multigrid else "its LU"
    modes = {"newton": f"Newton: the exact Jacobian, {made} every iteration",
             "frozen": f"quasi-Newton: the Jacobian {made} once a step, at its first iterate "
             "(the paper's eq. 28)",
             "refresh": f"modified Newton: the Jacobian and {kept} kept across iterations and "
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
    chosen = line_search_for(spec, problem)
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
    if problem.volumetric is not None:
        lines.append("volumetric strain: each cell's mean (B-bar, solver.volumetric = "
                     "cell_mean; its Jacobian adds the cells' mean products)")
    if any(hasattr(b, "stick_stiffness") for b in problem.boundaries):
        stick = problem.solver.stick_penalty  # "auto" resolved for the mesh
        auto = scene.solver.stick_penalty == "auto"
        why = " (auto, by the volumetric form)" if auto else ""
        lines.append(f"friction walls: stick stiffness {stick:g} E / h{why}, the normal "
                     f"penalty {spec.penalty:g} E / h")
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
        # decides). Trilinos ML where this PETSc has it, else GAMG with Chebyshev/Jacobi
        # smoothing (their iteration counts: docs/performance.md).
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


"""run.py SCENE --explain: what a scene's run is made of and what it leaves out, without
solving. Everything listed is read off the built problem (its terms, its functions, its
history, its outputs, its solver pieces), and every omission off `pruning.plan` with the
scene's field that decides it."""
from __future__ import annotations

from hopper_fenicsx.model import footprint as footprints
from hopper_fenicsx.model import state as problem_state
from hopper_fenicsx.model import time_scheme
from hopper_fenicsx.model.problem import Problem
from hopper_fenicsx.numerics import options as solver_options
from hopper_fenicsx.outputs import run_folder


def _where(function, problem) -> str:
    """Where a function's values live: nodes of V, stress points, cells, or its own space."""
    index_map = function.function_space.dofmap.index_map
    count, bs = index_map.size_global, function.function_space.dofmap.index_map_bs
    spaces = {problem.ctx.V.dofmap.index_map.size_global: "node",
              problem.ctx.Q.dofmap.index_map.size_global: "stress point",
              problem.mesh.topology.index_map(2).size_global: "cell"}
    return f"{bs} per {spaces.get(count, 'dof')} ({count * bs} values)"


def describe(problem, preceding: str | None = None) -> str:
    """The explanation of `problem` (collective: it counts over all ranks)."""
    scene, plan, ctx = problem.scene, problem.plan, problem.ctx
    kind = "quasi-static" if scene.loading.quasi_static else "dynamic"
    points = ctx.Q.dofmap.index_map.size_global
    lines = [f"{scene.name}: {kind} {scene.material.model}, P{scene.solver.degree} velocity, "
             f"{problem.dofs} velocity dofs, {points} stress points, {problem.comm.size} "
             f"rank(s); " + ("pruned (what the scene does not need is left out)" if plan.prune
                             else "--no-prune: every piece kept")]
    scheme = time_scheme.DESCRIPTION[scene.time.scheme]
    lines.append(f"time: {scheme}, dt = {scene.time.dt:g} s to t = {scene.time.t_end:g} s")
    law = plan.piece("viscous")
    lines.append(f"rate law: {scene.material.viscous}, " + (law.reason if plan.needed("viscous")
                                                          else f"left out ({law.reason})"))
    if preceding:
        lines.append(f"initial state: the end of scene '{preceding}' (run first, in memory; "
                     f"run.py {preceding} --explain shows it)")
    lines += ["", f"terms ({len(problem.terms)}):", *(f"  {name}" for name in problem.terms)]
    lines += ["", "fields held (owner.attribute: values per node or stress point):"]
    held = footprints.held_functions(problem)
    lines += [f"  {name}: {_where(f, problem)}" for name, f in held.items()]
    history, _ = problem_state.state(problem)
    lines += ["", "history (what a step leaves to the next; checkpointed):",
              *(f"  {name}" for name in history)]
    lines += ["", "boundaries:"]
    for b in problem.boundaries:
        state = ", ".join(b.state()) or "no history"
        lines.append(f"  {b.name}: kind {scene.boundaries[b.name].kind}, built as "
                     f"{type(b).__name__}; {state}")
    lines += ["", "outputs:", *(f"  {name}: {what}" for name, what in run_folder.files(problem))]
    solver_lines = solver_options.describe(problem, problem.solver)
    lines += ["", "solver:", *(f"  {line}" for line in solver_lines)]
    footprint = footprints.footprint(problem)
    lines += ["", f"footprint: {footprint['terms']} terms, residual {footprint['residual_nodes']} "
              f"and Jacobian {footprint['jacobian_nodes']} UFL nodes, "
              f"{footprint['stored_values']} stored values"]
    left = plan.left_out()
    lines += ["", f"left out ({len(left)}):" if left else "left out: nothing"]
    lines += [f"  {p.name}: absent, {p.reason}\n      ({p.what})" for p in left]
    zero = plan.kept_at_zero()
    if zero:
        lines += ["", "kept at a zero coefficient (--no-prune):",
                  *(f"  {p.name}: {p.reason}" for p in zero)]
    return "\n".join(lines) + "\n"


def explain(scene, comm, mesh_file, prune: bool = True, preceding: str | None = None) -> str:
    problem = Problem(scene, comm, mesh_file=mesh_file, prune=prune)
    return describe(problem, preceding)

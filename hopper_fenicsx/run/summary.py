"""summary.json of a run: its counts and times, the end state's equilibrium, what it left
out, and the errors it states (the work-precision study's and its own time-error estimate)."""
from __future__ import annotations

import time

from hopper_fenicsx.numerics.options import line_search_for
from hopper_fenicsx.outputs import known_errors
from hopper_fenicsx.platform import blas, compat
from hopper_fenicsx.silo import design


def end_state(problem, wall_rows: list[dict]) -> dict:
    """What the committed end state says: weight, reactions, momentum rate, flow pattern."""
    scene = problem.scene
    with problem.committed_state():
        out = {"weight": problem.measures.weight(),
               "reactions": problem.measures.vertical_reactions(),
               "flow": None}
        if not scene.loading.quasi_static and design.applies(scene):
            from hopper_fenicsx.silo.flow_pattern import flow_pattern
            last = max((r["time"] for r in wall_rows), default=None)
            out["flow"] = flow_pattern(problem, [r for r in wall_rows if r["time"] == last])
    out["momentum_rate"] = problem.measures.momentum_rate_vertical()
    return out


def summary_of(problem, record, comm, start: float, end: dict,
               time_error_estimate: dict | None) -> dict:
    """summary.json's contents (README's outputs table, docs/outputs.md)."""
    scene = problem.scene
    weight, reactions = end["weight"], end["reactions"]
    total = sum(reactions.values())
    converged = [h for h in record.history if h["converged"]]
    summary = {
        "scene": scene.name, "dofs": problem.dofs, "ranks": comm.size,
        "runtime_s": time.perf_counter() - start, "solve_time_s": record.runtime_s,
        "steps": record.steps, "iterations": record.iterations,
        "mean_iterations_per_step": record.iterations / max(1, record.steps),
        "jacobian_assemblies": record.jacobian_assemblies,
        "factorisations": record.factorisations, "retries": record.retries,
        "jacobian_mode": scene.solver.jacobian, "linear_solver": problem.solver.linear,
        "volumetric": "full" if problem.volumetric is None else "cell_mean",
        "stick_penalty": problem.solver.stick_penalty,
        "linear_iterations": sum(h["linear_iterations"] for h in record.history),
        "weight": weight, "reaction_vertical": total, "reactions_vertical": reactions,
        # The step's momentum balance: what the boundaries carry is the weight plus the
        # rate of vertical momentum (a discharge that is still speeding up or slowing
        # down; zero at rest and in quasi-static scenes).
        "momentum_rate_vertical": end["momentum_rate"],
        "equilibrium_error": abs(total - weight - end["momentum_rate"]) / weight
        if weight > 0 else 0.0,
        "dolfinx_version": compat.DOLFINX_VERSION, "terms": problem.term_names(),
        # What the scene left out and why (pruning); with --no-prune, what was kept in at a
        # zero coefficient.
        "pruned": problem.plan.prune,
        "left_out": {p.name: p.reason for p in problem.plan.left_out()},
        "kept_at_zero": {p.name: p.reason for p in problem.plan.kept_at_zero()},
        "velocity_degree": scene.solver.degree,
        # The BLAS that PETSc and MUMPS run on here (the factorisations' speed).
        "blas": blas.in_use(),
        "line_search": line_search_for(scene.solver, problem),
        # Of the converged steps that iterated: the share whose last iteration contracted
        # the residual by 100 or more (Newton's quadratic end game).
        "fast_final_contraction_fraction": _fast_fraction(converged),
    }
    if converged and "discharge_rate" in converged[-1]:
        summary["final_discharge_rate"] = converged[-1]["discharge_rate"]
        summary["final_inflow_rate"] = converged[-1]["inflow_rate"]
    if time_error_estimate is not None:
        summary["time_error_estimate"] = time_error_estimate
    if end["flow"] is not None:
        summary["flow_pattern"] = end["flow"]
    # The work-precision study's errors for this mesh, degree and dt, where it studied
    # this scene (known_errors); null where it did not.
    summary["study_errors"] = known_errors.lookup(scene)
    return summary


def error_line(summary: dict) -> str:
    """The run's stated errors in a line (summary.json's `time_error_estimate` and
    `study_errors`), or ''."""
    parts = []
    estimate = summary.get("time_error_estimate") or {}
    if "segment_normal" in estimate:
        parts.append(f"time error (companion at dt = {estimate['companion_dt']:g} s) "
                     f"{100 * estimate['segment_normal']:.2g}% in segment forces, "
                     f"{100 * estimate['profile']:.2g}% in profiles")
    study = summary.get("study_errors") or {}
    kinds = [kind for kind in ("spatial", "temporal") if study.get(kind)]
    pct = lambda value: f"{100 * value:.2g}%"  # noqa: E731
    known = [f"{kind} {pct(study[kind]['segment_normal'])} / {pct(study[kind]['profile'])}"
             for kind in kinds]
    if known:
        parts.append("the work-precision study's error for this mesh and step (segment "
                     f"forces / profiles): {', '.join(known)}")
    away = [f"{kind} {pct(study[kind]['segment_normal_away'])} / "
            f"{pct(study[kind]['profile_away'])}" for kind in kinds
            if "segment_normal_away" in study[kind]]
    if away:
        band = ", ".join(f"{kind} {pct(study[kind]['transition'])}" for kind in kinds
                         if "transition" in study[kind])
        parts.append(f"without the bin-hopper transition's segments {', '.join(away)}"
                     + (f" (those segments: {band})" if band else ""))
    return "; ".join(parts)




def _fast_fraction(steps: list[dict], below: float = 0.01) -> float:
    contractions = [h["last_contraction"] for h in steps if h["iterations"] > 0]
    if not contractions:
        return 1.0
    return sum(1 for c in contractions if c < below) / len(contractions)

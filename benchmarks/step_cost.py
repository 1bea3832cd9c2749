"""A discharge step's cost against its floor, per mesh size.

    mpirun -n 2 /usr/bin/python3 benchmarks/step_cost.py [--sizes 0.05,0.025,0.0125]
        [--steps 50] [--set KEY=VALUE ...]

Each size runs the default discharge (its fill first) for `--steps` steps of the scene's dt,
without output files, and splits the mean step of the time loop (summary.json solve_time_s
over the steps) into the parts history.csv records: assembly (residuals and Jacobians, the
return map's time taken out), return map and tangent, the linear solves (factorisations and
back-solves), and the rest of the loop (the step's start: stress convection and Jaumann
rotation; the commit; the step's figures; Python between them).

The floor is measured on the same problem, build and ranks, at the run's last state: one
residual assembly, one return map over all points, one tangent, one Jacobian assembly, one
numeric LU factorisation (MUMPS, its analysis done before), one back-solve and one
matrix-free Jacobian action, each the median of 5. A step's floor is these at the counts the
run made of each (history.csv: residual evaluations, each with its return map; Jacobian
assemblies, each with its tangent; factorisations; a back-solve per iteration, or per Krylov
iteration with an action each; in the Krylov mode a tangent per iteration): the cost of the
same work with nothing around it.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import dolfinx.fem.petsc
from mpi4py import MPI
from petsc4py import PETSc

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hopper_fenicsx import load_scene, run_scene  # noqa: E402
from hopper_fenicsx.numerics.linear import direct_lu  # noqa: E402


def timed(comm, action, repeats: int = 5) -> float:
    """The median over `repeats` of the slowest rank's time for `action()` (collective)."""
    times = []
    for _ in range(repeats):
        comm.Barrier()
        start = time.perf_counter()
        action()
        times.append(comm.allreduce(time.perf_counter() - start, op=MPI.MAX))
    return statistics.median(times)


def floor_parts(problem) -> dict:
    comm = problem.comm
    b = dolfinx.fem.petsc.create_vector(problem.residual_form)
    A = dolfinx.fem.petsc.create_matrix(problem.jacobian_form)

    def residual():
        with b.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, problem.residual_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    def jacobian():
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(A, problem.jacobian_form, problem.bcs)
        A.assemble()

    parts = {"return map": timed(comm, problem.before_residual),
             "residual": timed(comm, residual),
             "tangent": timed(comm, problem.before_jacobian),
             "jacobian": timed(comm, jacobian)}
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix("step_cost_")
    ksp.setType("preonly")
    ksp.setOperators(A)
    direct_lu(ksp.getPC())  # the step solver's LU and its options
    ksp.setUp()  # the symbolic analysis, once, as the solver's first step does
    x = b.duplicate()

    def factorise():
        A.assemble()  # a new state: the next set-up refactors, numerically
        ksp.setOperators(A)
        ksp.setUp()

    parts["factorisation"] = timed(comm, factorise)
    parts["back-solve"] = timed(comm, lambda: ksp.solve(b, x))
    action = problem.jacobian_action_form(problem.v_n)
    y = dolfinx.fem.petsc.create_vector(action)

    def apply():
        with y.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(y, action)
        y.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    parts["action"] = timed(comm, apply)
    for obj in (ksp, x, b, A, y):
        obj.destroy()
    return parts


def measure(h: float, steps: int, overrides: list[str], comm) -> dict:
    base = load_scene("discharge", overrides)
    dt = base.time.dt
    scene = load_scene("discharge", [f"geometry.mesh_size={h}", f"time.t_end={steps * dt}",
                                     "output.times=[]", "output.xdmf=false",
                                     "output.figures=false", *overrides])
    directory = Path(comm.bcast(tempfile.mkdtemp(prefix="hopper-step-cost-")
                                if comm.rank == 0 else None))
    result = run_scene(scene, directory / "run", comm, quiet=True)
    summary = result.summary
    rows = [r for r in result.history if r["converged"]]
    n = summary["iterations"] / summary["steps"]
    loop = summary["solve_time_s"] / summary["steps"]
    real = {"assembly": sum(r["assembly_seconds"] for r in rows) / len(rows),
            "return map + tangent": sum(r["return_map_seconds"] for r in rows) / len(rows),
            "linear solves": sum(r["solve_seconds"] for r in rows) / len(rows)}
    # A retried step's failed attempt (its time over the converged steps), then the rest.
    real["failed attempts"] = sum(r["seconds"] for r in result.history
                                  if not r["converged"]) / summary["steps"]
    real["rest of the loop"] = loop - sum(real.values())
    parts = floor_parts(result.problem)
    comm.Barrier()
    if comm.rank == 0:
        shutil.rmtree(directory)  # made above, by this script, for this run alone

    def per_step(key):
        return sum(r[key] for r in rows) / len(rows)
    spec = scene.solver
    krylov = spec.linear == "krylov" and spec.jacobian != "newton"
    counts = {"residual": per_step("residual_evaluations"),
              "return map": per_step("residual_evaluations"),
              "jacobian": per_step("jacobian_assemblies"),
              "tangent": n if krylov else per_step("jacobian_assemblies"),
              "factorisation": per_step("factorisations"),
              "back-solve": per_step("linear_iterations") if krylov else n,
              "action": per_step("linear_iterations") if krylov else 0.0}
    floor = sum(counts[k] * parts[k] for k in parts)
    return {"h": h, "dofs": result.problem.dofs, "iterations": n, "loop": loop,
            "retries": summary["retries"],
            "floor": floor, "real": real, "parts": parts, "counts": counts}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="0.05,0.025,0.0125")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD
    out = print if comm.rank == 0 else (lambda *a, **k: None)
    out(f"{comm.size} rank(s), {args.steps} steps of the gate opening per size")
    out("| mesh_size | dofs | it/step (retries) | step (ms) | floor (ms) | step/floor "
        "| assembly | return map + tangent | linear solves | failed attempts "
        "| rest of the loop |")
    out("|---|---|---|---|---|---|---|---|---|---|---|")
    floors = []
    for h in (float(x) for x in args.sizes.split(",")):
        m = measure(h, args.steps, args.overrides, comm)
        shares = " | ".join(f"{1e3 * v:.1f} ({100 * v / m['loop']:.0f}%)"
                            for v in m["real"].values())
        out(f"| {h:g} | {m['dofs']} | {m['iterations']:.2f} ({m['retries']}) | "
            f"{1e3 * m['loop']:.1f} | "
            f"{1e3 * m['floor']:.1f} | {m['loop'] / m['floor']:.2f} | {shares} |", flush=True)
        floors.append(m)
    out("\nfloor parts (ms, one of each, the slowest rank):")
    for m in floors:
        out(f"  {m['h']:g}: " + ", ".join(f"{k} {1e3 * v:.2f} x {m['counts'][k]:.2f}"
                                          for k, v in m["parts"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The 3-D elastic-dynamic operator's linear solve against the number of dofs: LU against
multigrid, one rank against two.

    /usr/bin/python3 benchmarks/scaling_3d.py [--cells 6,8,12,16,24,34] [--degree 2]
        [--solvers lu,amg] [--lu-max-dofs 120000] [--ranks 1] [--rtol 1e-8]

The operator is the Jacobian at rest of the project's own "stress" and "inertia" terms
(model.forms.bulk_terms of an elastic dynamic scene: the default material, E = 5e7 Pa,
nu = 0.3, rho = 1600, at the discharge scene's dt), on the unit cube of n^3 x 6
tetrahedra, clamped at z = 0 and loaded by its weight. "lu" is the project's MUMPS LU
(numerics.linear.direct_lu); "amg" is CG preconditioned by GAMG with the six rigid-body
modes as near-nullspace (numerics.linear.rigid_body_modes), to a relative residual of
`--rtol`. Each case runs in a process group of its own (mpirun), so that its peak memory
is its own. One row per case: dofs, assembly, setup (the factorisation or the multigrid
hierarchy), solve, iterations, the true relative residual, the peak resident memory of
the largest rank and summed over the ranks; then per solver and rank count the exponents
of a least-squares fit against dofs (time ~ dofs^a), and the speedup of the most ranks
over one where both ran.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.scaling import fit  # noqa: E402
from hopper_fenicsx.cli import launcher  # noqa: E402  (no MPI: the ranks start it)


def operator_and_load(n: int, degree: int):
    """(A, b, V, comm) of the clamped cube: the stress and inertia terms' Jacobian at rest."""
    import types

    import dolfinx.fem
    import dolfinx.fem.petsc
    import dolfinx.mesh
    import numpy as np
    import ufl
    from mpi4py import MPI
    from petsc4py import PETSc

    from hopper_fenicsx import load_scene
    from hopper_fenicsx.materials.elastic import ElasticMaterial
    from hopper_fenicsx.model import forms, pruning
    from hopper_fenicsx.platform import compat
    from hopper_fenicsx.scene.spec import MaterialSpec

    mesh = dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, n, n, n)
    V = compat.vector_space(mesh, degree)
    Q = compat.quadrature_space(mesh, forms.quadrature_degree(degree),
                                forms.stress_components(3))
    dt_value = load_scene("discharge", []).time.dt
    dt = dolfinx.fem.Constant(mesh, PETSc.ScalarType(dt_value))
    ctx = forms.FormContext(
        mesh=mesh, facet_tags=None, boundary_ids={}, velocity_degree=degree, V=V, Q=Q,
        v=dolfinx.fem.Function(V), v_n=dolfinx.fem.Function(V),
        stress_n=dolfinx.fem.Function(Q), dt=dt,
        inverse_dt=dolfinx.fem.Constant(mesh, PETSc.ScalarType(1 / dt_value)), time=dt,
        gravity=dolfinx.fem.Constant(mesh, np.array([0.0, 0.0, -9.81])), E=MaterialSpec().E)
    scene = types.SimpleNamespace(
        material=MaterialSpec(model="elastic"), boundaries={},
        loading=types.SimpleNamespace(gravity=9.81, quasi_static=False))
    terms = forms.bulk_terms(ctx, ElasticMaterial(scene.material, ctx), scene,
                             pruning.plan(scene))
    operator = terms["stress"] + terms["inertia"]
    a = dolfinx.fem.form(ufl.derivative(operator, ctx.v, ufl.TrialFunction(V)))
    facets = dolfinx.mesh.locate_entities_boundary(mesh, 2, lambda X: np.isclose(X[2], 0.0))
    clamp = dolfinx.fem.dirichletbc(np.zeros(3, dtype=PETSc.ScalarType),
                                    dolfinx.fem.locate_dofs_topological(V, 2, facets), V)
    A = dolfinx.fem.petsc.assemble_matrix(a, bcs=[clamp])
    A.assemble()
    b = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(-terms["gravity"]))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    compat.set_bc(b, [clamp])
    return A, b, V, mesh.comm


def make_ksp(A, V, solver: str, rtol: float):
    from petsc4py import PETSc

    from hopper_fenicsx.numerics import linear
    ksp = PETSc.KSP().create(A.getComm())
    ksp.setOptionsPrefix(f"scaling3d_{solver}_")
    ksp.setOperators(A)
    if solver == "lu":
        ksp.setType("preonly")
        linear.direct_lu(ksp.getPC())
    else:
        A.setNearNullSpace(linear.rigid_body_modes(V))
        ksp.setType("cg")
        # the true residual, so that LU and CG are held to one measure
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        ksp.setTolerances(rtol=rtol, max_it=1000)
        ksp.getPC().setType("gamg")
    ksp.setFromOptions()
    return ksp


def run_case(n: int, degree: int, solver: str, rtol: float) -> None:
    """Inside mpirun: one case, one JSON line on rank 0."""
    import resource

    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    comm.Barrier()
    start = time.perf_counter()
    A, b, V, comm = operator_and_load(n, degree)
    comm.Barrier()
    assembled = time.perf_counter()
    ksp = make_ksp(A, V, solver, rtol)
    ksp.setUp()
    comm.Barrier()
    set_up = time.perf_counter()
    x = A.createVecRight()
    ksp.solve(b, x)
    comm.Barrier()
    solved = time.perf_counter()
    # MUMPS without METIS can return NaN silently: the true residual says whether it solved
    r = b.duplicate()
    A.mult(x, r)
    r.axpy(-1.0, b)
    residual = r.norm() / b.norm()
    peak = comm.gather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, root=0)
    if comm.rank == 0:
        print(json.dumps({
            "n": n, "solver": solver, "ranks": comm.size, "dofs": V.dofmap.index_map.size_global
            * V.dofmap.index_map_bs, "assembly_s": assembled - start, "setup_s": set_up - assembled,
            "solve_s": solved - set_up, "iterations": ksp.getIterationNumber(),
            "converged": ksp.getConvergedReason() > 0 and residual < 1e-6,
            "residual": residual, "peak_rank_mb": max(peak), "peak_total_mb": sum(peak)}),
            flush=True)


def print_fits(results) -> None:
    for solver in sorted({r["solver"] for r in results}):
        for ranks in sorted({r["ranks"] for r in results}):
            case = [r for r in results if r["solver"] == solver and r["ranks"] == ranks]
            if not case:
                continue
            dofs = [r["dofs"] for r in case]
            print(f"{solver}, {ranks} rank(s): setup ~ dofs^"
                  f"{fit(dofs, [r['setup_s'] for r in case]):.2f}, solve ~ dofs^"
                  f"{fit(dofs, [r['solve_s'] for r in case]):.2f}, setup + solve ~ dofs^"
                  f"{fit(dofs, [r['setup_s'] + r['solve_s'] for r in case]):.2f}, memory ~ dofs^"
                  f"{fit(dofs, [r['peak_total_mb'] for r in case]):.2f}")
    for r in results:
        one = [q for q in results if q["ranks"] == 1 and q["n"] == r["n"]
               and q["solver"] == r["solver"]]
        if r["ranks"] > 1 and one:
            total = lambda q: q["setup_s"] + q["solve_s"]  # noqa: E731
            print(f"speedup {r['solver']} at {r['dofs']} dofs, {r['ranks']} ranks over 1: "
                  f"{total(one[0]) / total(r):.2f} (setup + solve), "
                  f"{one[0]['assembly_s'] / r['assembly_s']:.2f} (assembly)")


def dofs_of(n: int, degree: int) -> int:
    return 3 * (degree * n + 1) ** 3


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", default="6,8,12,16,24,34", help="cells per cube edge")
    parser.add_argument("--degree", type=int, default=2)
    parser.add_argument("--solvers", default="lu,amg")
    parser.add_argument("--lu-max-dofs", type=int, default=120_000,
                        help="skip LU above this many dofs (its 3-D fill: time and memory)")
    parser.add_argument("--ranks", default="1", help="e.g. 1,2 for the speedup")
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--case", nargs=2, metavar=("N", "SOLVER"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.case:
        run_case(int(args.case[0]), args.degree, args.case[1], args.rtol)
        return 0
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    results = []
    print("| n | dofs | solver | ranks | assembly (s) | setup (s) | solve (s) | iterations "
          "| residual | peak/rank (MB) | peak total (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in [int(c) for c in args.cells.split(",")]:
        for solver in args.solvers.split(","):
            if solver == "lu" and dofs_of(n, args.degree) > args.lu_max_dofs:
                continue
            for ranks in [int(r) for r in args.ranks.split(",")]:
                command = launcher.command(ranks, ["--case", str(n), solver, "--degree",
                                                   str(args.degree), "--rtol", str(args.rtol)],
                                           __file__)
                done = subprocess.run(command, env=env, capture_output=True, text=True)
                lines = [x for x in done.stdout.splitlines() if x.startswith("{")]
                if done.returncode or not lines:
                    tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
                    print(f"| {n} | | {solver} | {ranks} | failed: {tail} |||||||", flush=True)
                    continue
                r = json.loads(lines[-1])
                results.append(r)
                flag = "" if r["converged"] else " (NOT CONVERGED)"
                print(f"| {n} | {r['dofs']} | {solver} | {ranks} | {r['assembly_s']:.2f} | "
                      f"{r['setup_s']:.2f} | {r['solve_s']:.2f} | {r['iterations']} | "
                      f"{r['residual']:.1e}{flag} | {r['peak_rank_mb']:.0f} | "
                      f"{r['peak_total_mb']:.0f} |", flush=True)
    print()
    print_fits([r for r in results if r["converged"]])
    return 0


if __name__ == "__main__":
    sys.exit(main())

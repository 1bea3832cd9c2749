"""A discharge step's cost and memory against the number of dofs, LU against multigrid.

    /usr/bin/python3 benchmarks/scaling.py [--sizes 0.05,0.025,0.0125] [--linear direct]
        [--ranks 1,2] [--steps 3] [--set KEY=VALUE ...]

(about 15 minutes with the defaults; `--linear direct,amg` adds multigrid, which took over
8 minutes for one rank at 0.025.)

Each case (mesh size, `solver.linear`, ranks) runs in a process group of its own, started
with mpirun, so that its peak memory is its own: the default discharge (its fill first) for
`--steps` steps of the scene's dt, without output files. It prints one row per case (dofs,
iterations and linear iterations a step, retries, the mean step of the time loop, the loop's
time per Newton iteration, failed attempts' included, which takes the gate opening's varying
iteration counts out of the comparison, and the peak resident memory summed over the ranks)
and then, per linear solver and rank count, the exponents of a least-squares fit of time
and memory against dofs (time ~ dofs^a), and the speedup of the most ranks over one where
both ran.

"direct" is MUMPS's LU of every Newton iteration's Jacobian; "amg" is GMRES preconditioned by
GAMG with the rigid-body modes as near-nullspace (solver.linear = "amg").
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from hopper_fenicsx.cli import launcher  # noqa: E402  (no MPI: the ranks start it)


def run_case(h: float, linear: str, steps: int, overrides: list[str]) -> None:
    """Inside mpirun: one case, one JSON line on rank 0."""
    from mpi4py import MPI

    from hopper_fenicsx import load_scene, run_scene

    comm = MPI.COMM_WORLD
    base = load_scene("discharge", overrides)
    scene = load_scene("discharge", [f"geometry.mesh_size={h}", f"solver.linear={linear}",
                                     f"time.t_end={steps * base.time.dt}", "output.times=[]",
                                     "output.xdmf=false", "output.figures=false", *overrides])
    directory = Path(comm.bcast(tempfile.mkdtemp(prefix="hopper-scaling-")
                                if comm.rank == 0 else None))
    result = run_scene(scene, directory / "run", comm, quiet=True)
    summary = result.summary
    rows = [r for r in result.history if r["converged"]]
    peak_kb = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    if comm.rank == 0:
        print(json.dumps({
            "h": h, "linear": linear, "ranks": comm.size, "dofs": result.problem.dofs,
            "iterations": summary["iterations"] / summary["steps"],
            "linear_iterations": sum(r["linear_iterations"] for r in rows) / len(rows),
            "retries": summary["retries"],
            "step_s": summary["solve_time_s"] / summary["steps"],
            "iteration_s": summary["solve_time_s"] / max(1, sum(
                r["iterations"] for r in result.history)),
            "peak_mb": peak_kb / 1024}), flush=True)
        import shutil
        shutil.rmtree(directory, ignore_errors=True)  # made here, above


def fit(xs, ys) -> float:
    """The slope of log y against log x (least squares); nan with fewer than 2 points."""
    if len(xs) < 2:
        return math.nan
    lx, ly = [math.log(x) for x in xs], [math.log(y) for y in ys]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sum((a - mx) ** 2 for a in lx)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="0.05,0.025,0.0125")
    parser.add_argument("--linear", default="direct")
    parser.add_argument("--ranks", default="1,2")
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--case", nargs=2, metavar=("H", "LINEAR"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.case:
        run_case(float(args.case[0]), args.case[1], args.steps, args.overrides)
        return 0
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    results = []
    print("| mesh_size | dofs | solver | ranks | it/step | linear it/step | retries "
          "| step (ms) | iteration (ms) | peak memory (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for h in [float(x) for x in args.sizes.split(",")]:
        for linear in args.linear.split(","):
            for ranks in [int(r) for r in args.ranks.split(",")]:
                # As `run.py -n` starts the ranks (its MPI transport), 1 rank included.
                command = launcher.command(ranks, ["--case", str(h), linear, "--steps",
                                                   str(args.steps)], __file__)
                for override in args.overrides:
                    command += ["--set", override]
                done = subprocess.run(command, env=env, capture_output=True, text=True)
                lines = [x for x in done.stdout.splitlines() if x.startswith("{")]
                if done.returncode or not lines:
                    tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
                    print(f"| {h} | | {linear} | {ranks} | failed: {tail} ||||||", flush=True)
                    continue
                r = json.loads(lines[-1])
                results.append(r)
                print(f"| {h} | {r['dofs']} | {linear} | {ranks} | {r['iterations']:.2f} | "
                      f"{r['linear_iterations']:.1f} | {r['retries']} | "
                      f"{1000 * r['step_s']:.0f} | {1000 * r['iteration_s']:.0f} | "
                      f"{r['peak_mb']:.0f} |", flush=True)
    print()
    for linear in args.linear.split(","):
        for ranks in sorted({r["ranks"] for r in results}):
            case = [r for r in results if r["linear"] == linear and r["ranks"] == ranks]
            dofs = [r["dofs"] for r in case]
            if not case:
                continue
            print(f"{linear}, {ranks} rank(s): step ~ dofs^"
                  f"{fit(dofs, [r['step_s'] for r in case]):.2f}, iteration ~ dofs^"
                  f"{fit(dofs, [r['iteration_s'] for r in case]):.2f}, memory ~ dofs^"
                  f"{fit(dofs, [r['peak_mb'] for r in case]):.2f}")
    for r in results:
        one = [q for q in results if q["ranks"] == 1 and q["h"] == r["h"]
               and q["linear"] == r["linear"]]
        if r["ranks"] > 1 and one:
            print(f"speedup {r['linear']} at {r['dofs']} dofs, {r['ranks']} ranks over 1: "
                  f"{one[0]['step_s'] / r['step_s']:.2f} a step, "
                  f"{one[0]['iteration_s'] / r['iteration_s']:.2f} an iteration")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Solver modes on one scene: cost against the difference from full Newton.

    mpirun -n 2 /usr/bin/python3 benchmarks/solver_modes.py --t-end 0.1
    mpirun -n 2 /usr/bin/python3 benchmarks/solver_modes.py --t-end 0.1 --set geometry.mesh_size=0.025

Each mode runs the same scene over the same window; the table gives the steps, retries,
nonlinear and linear (Krylov) iterations, Jacobian assemblies, PETSc-counted
factorisations, the share of steps whose last iteration contracted the residual 100-fold,
the run time, and the largest wall-pressure difference from
the Newton run at the window's end, relative to the largest wall pressure. A mode whose
steps did not follow Newton's step sizes (retries) differs by time-discretisation error,
not by solver tolerance; the table says so.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hopper_fenicsx import load_scene, run_scene  # noqa: E402
from hopper_fenicsx.errors import SolverError  # noqa: E402
from hopper_fenicsx.outputs.io import read_csv  # noqa: E402

MODES = {
    "newton": ["solver.jacobian=newton", "solver.linear=direct"],
    "frozen-krylov": ["solver.jacobian=frozen", "solver.linear=krylov"],
    "frozen-chord": ["solver.jacobian=frozen", "solver.linear=direct"],
    "refresh": ["solver.jacobian=refresh", "solver.linear=direct"],
}


def wall_pressures(directory: Path, t: float) -> dict:
    rows = [r for r in read_csv(directory / "wall_pressure.csv") if abs(r["time"] - t) < 1e-9]
    return {(r["wall"], r["x"], r["y"]): r["p_n"] for r in rows}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="discharge")
    parser.add_argument("--t-end", type=float, default=0.1)
    parser.add_argument("--modes", default="newton,frozen-krylov",
                        help=f"comma-separated, from {', '.join(MODES)}; newton first")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD
    modes = args.modes.split(",")
    if modes[0] != "newton":
        parser.error("the first mode must be newton (the reference)")
    root = Path(comm.bcast(tempfile.mkdtemp(prefix="solver-modes-") if comm.rank == 0
                           else None, root=0))
    window = [f"time.t_end={args.t_end}", "output.times=[]", "output.xdmf=false",
              "output.figures=false"]
    rows, reference, reference_dts, dofs = [], None, None, "?"
    for mode in modes:
        scene = load_scene(args.scene, args.set + window + MODES[mode])
        try:
            result = run_scene(scene, root / mode, comm, quiet=True)
        except SolverError as err:
            rows.append((mode, f"failed: {err}"))
            continue
        s = result.summary
        history = read_csv(result.directory / "history.csv")
        good = [h for h in history if h["converged"] == 1]
        dts = [h["dt"] for h in good]
        pressures = wall_pressures(result.directory, good[-1]["time"])
        if reference is None:
            reference, reference_dts, difference = pressures, dts, 0.0
        else:
            scale = max(abs(p) for p in reference.values())
            difference = max(abs(pressures[k] - reference[k]) for k in reference) / scale
        linear = int(sum(h["linear_iterations"] for h in history))
        same_steps = "" if dts == reference_dts else " (other step sizes)"
        rows.append((mode, f"{s['steps']:5d} | {s['retries']:3d} | {s['iterations']:6d} | "
                           f"{s['mean_iterations_per_step']:6.2f} | {linear:7d} | "
                           f"{s['jacobian_assemblies']:6d} | {s['factorisations']:6d} | "
                           f"{s['fast_final_contraction_fraction']:.2f} | "
                           f"{s['runtime_s']:7.1f} | {difference:.1e}{same_steps}"))
        dofs = s["dofs"]
    if comm.rank == 0:
        print(f"{args.scene}, t_end = {args.t_end} s, {dofs} dofs, {comm.size} rank(s), "
              f"{' '.join(args.set) or 'defaults'}")
        print("| mode | steps | retries | iterations | per step | linear | assemblies | "
              "factorisations | last contraction < 0.01 | time (s) | max dp/p vs newton |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for mode, text in rows:
            print(f"| {mode} | {text} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

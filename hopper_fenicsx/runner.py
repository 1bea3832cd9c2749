"""Run a scene end to end and write the output contract; `run.py` is a thin layer over this.

    from hopper_fenicsx import load_scene, run_scene
    result = run_scene(load_scene("fill", ["material.E=5e7"]), "results/fill")
    result.summary["equilibrium_error"], result.wall_rows[:3]
"""
from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from mpi4py import MPI

from . import compat, io
from .errors import SceneError, SolverError
from .problem import Problem, check_mesh_names, prepare_mesh_file
from .scene import Scene, builtin_scenes, load_scene
from .progress import Progress
from .solver import check_petsc_options, simulate


@dataclass
class RunResult:
    directory: Path
    summary: dict
    wall_rows: list  # rank 0 only (empty elsewhere)
    history: list
    problem: Problem


def _rank0_print(comm):
    def log(*args, **kwargs):
        if comm.rank == 0:
            print(*args, **kwargs, flush=True)
    return log


def _progress(label: str, t_end: float, comm, quiet: bool):
    """Rank 0's progress line (None elsewhere, and with quiet)."""
    return None if quiet or comm.rank != 0 else Progress(label, t_end)


def validate(scene: Scene, comm=MPI.COMM_WORLD) -> Path:
    """Everything that can be checked before any output exists: the mesh and its names."""
    mesh_file = None
    error = None
    if comm.rank == 0:
        try:
            mesh_file = prepare_mesh_file(scene)
            check_mesh_names(scene, mesh_file)
        except SceneError as err:
            error = err
    error = comm.bcast(error, root=0)
    if error is not None:
        raise error
    check_petsc_options(scene.solver)  # every rank: a throwaway solver on COMM_SELF
    return Path(comm.bcast(mesh_file, root=0))


def _preceding_scene(scene: Scene) -> Scene | None:
    """The scene whose end state this one starts from (`initial.from_scene`), if any."""
    name = scene.initial.from_scene
    if not name:
        return None
    path = Path(name)
    if path.suffix == ".toml" and not path.is_absolute():
        name = str(Path(scene.base_dir) / path)
    first = load_scene(name, allow_script=True)  # its mesh is replaced: nothing runs
    if first.initial.from_scene:
        raise SceneError("initial.from_scene", f"'{name}' itself starts from another scene; "
                         "chain at most one preceding scene")
    # The initial state belongs to this scene's bin and material: the preceding scene runs
    # on this scene's mesh, with its material (but its own viscosity: a quasi-static fill's
    # velocity is a loading rate, not a flow), and keeps its own loading, walls and solver.
    material = dataclasses.replace(scene.material, viscosity=first.material.viscosity)
    return first.replace(geometry=scene.geometry, mesh=scene.mesh, material=material,
                         base_dir=scene.base_dir)


def _run_preceding(first: Scene, name: str, mesh_file: Path, comm, log,
                   quiet: bool = False) -> Problem:
    """Run the preceding scene `first` in memory; its problem's mesh and state seed the
    run of scene `name`."""
    problem = Problem(first, comm, mesh_file=mesh_file)
    problem.apply_initial_velocity()
    log(f"{name}: initial state from '{first.name}' ({problem.dofs} velocity dofs)")
    try:
        progress = _progress(f"{first.name} (initial state)", first.time.t_end, comm, quiet)
        record = simulate(problem, log=lambda *a, **k: None, progress=progress)
        if progress is not None:
            progress.close()
    except SolverError as err:
        err.args = (f"initial state ('{first.name}'): {err.args[0]}",)
        raise
    log(f"{first.name}: {record.steps} steps, {record.iterations} iterations, "
        f"{record.runtime_s:.1f} s")
    return problem


def run_scene(scene: Scene, directory, comm=MPI.COMM_WORLD, quiet: bool = False) -> RunResult:
    """Run `scene` and write fields, wall pressures, history and summary into `directory`.

    Raises SceneError before anything is written, SolverError (after keeping the partial
    output as DIRECTORY.failed) if a step does not converge.
    """
    mesh_file = validate(scene, comm)
    try:
        return _run(scene, directory, comm, quiet, mesh_file)
    finally:
        # A mesh made for this run (not a stored or user file) goes with it.
        if comm.rank == 0 and scene.mesh_path() is None and \
                mesh_file.parent.name.startswith("hopper-mesh-"):
            shutil.rmtree(mesh_file.parent, ignore_errors=True)


def _run(scene, directory, comm, quiet, mesh_file) -> RunResult:
    log = (lambda *a, **k: None) if quiet else _rank0_print(comm)
    start = time.perf_counter()
    preceding = _preceding_scene(scene)  # a bad one fails before any output exists
    if preceding is not None:
        check_petsc_options(preceding.solver)
    staged = io.StagedDirectory(Path(directory), comm)
    out = staged.path
    try:
        if preceding is not None:
            first = _run_preceding(preceding, scene.name, mesh_file, comm, log, quiet)
            problem = Problem(scene, comm, mesh_file=mesh_file,
                              mesh=(first.mesh, first.facet_tags))
            problem.load_state(first)
        else:
            problem = Problem(scene, comm, mesh_file=mesh_file)
        problem.apply_initial_velocity()  # after load_state: it replaces the rest state
    except SolverError:
        staged.fail()
        raise
    except SceneError:
        staged.discard()  # e.g. an initial velocity that is not finite on the mesh
        raise
    if comm.rank == 0:
        (out / "scene.toml").write_text(scene.to_toml())
    late = [t for t in scene.output.times if t > scene.time.t_end * (1 + 1e-12)]
    if late:
        log(f"{scene.name}: output.times after t_end = {scene.time.t_end:g} s are not "
            f"reached: {', '.join(f'{t:g}' for t in late)}")
    log(f"{scene.name}: {problem.dofs} velocity dofs on {comm.size} rank(s); "
        f"terms: {', '.join(problem.term_names())}")

    fields = io.FieldWriter(problem, out / "fields.xdmf") if scene.output.xdmf else None
    stations = io.WallStations(problem)
    wall_rows: list = []
    reaction_rows: list = []
    written = []

    def on_output(t):
        with problem.committed_state():
            wall_rows.extend(stations.rows(t))
            reaction_rows.extend(io.reaction_rows(problem, t))
            if fields is not None:
                fields.write(t)
        written.append(t)
        if comm.rank == 0:
            io.write_csv(out / "wall_pressure.csv", io.WALL_COLUMNS, wall_rows)
            io.write_csv(out / "reactions.csv", io.REACTION_COLUMNS, reaction_rows)

    if scene.initial.from_scene:
        on_output(0.0)  # the state the run starts from
    progress = _progress(scene.name, scene.time.t_end, comm, quiet)
    if progress is not None:
        log = progress.message  # a retry's line goes above the live progress line
    try:
        record = simulate(problem, on_output=on_output, log=log, progress=progress)
        if progress is not None:
            progress.close()
    except SolverError as err:
        if progress is not None:
            progress.close()
        last_good = getattr(err, "last_good_time", None)
        if last_good is not None and last_good > 0 and (not written or written[-1] < last_good):
            on_output(last_good)  # keep the last good state readable
        if fields is not None:
            fields.close()
        if comm.rank == 0:
            io.write_history(out, scene.output, getattr(err, "history", []))
        failed = staged.fail()
        err.args = (f"{err.args[0]}; output up to the last good step (t = {last_good:.6g} s) "
                    f"is in {failed}",)
        raise
    if fields is not None:
        fields.close()

    with problem.committed_state():
        weight = problem.weight()
        reactions = problem.vertical_reactions()
    total = sum(reactions.values())
    converged = [h for h in record.history if h["converged"]]
    summary = {
        "scene": scene.name, "dofs": problem.dofs, "ranks": comm.size,
        "runtime_s": time.perf_counter() - start, "solve_time_s": record.runtime_s,
        "steps": record.steps, "iterations": record.iterations,
        "mean_iterations_per_step": record.iterations / max(1, record.steps),
        "jacobian_assemblies": record.jacobian_assemblies,
        "factorisations": record.factorisations, "retries": record.retries,
        "jacobian_mode": scene.solver.jacobian, "linear_solver": scene.solver.linear,
        "linear_iterations": sum(h["linear_iterations"] for h in record.history),
        "weight": weight, "reaction_vertical": total, "reactions_vertical": reactions,
        "equilibrium_error": abs(total - weight) / weight if weight > 0 else 0.0,
        "dolfinx_version": compat.DOLFINX_VERSION, "terms": problem.term_names(),
        "velocity_degree": scene.solver.degree,
        "line_search": scene.solver.line_search,
        # Of the converged steps that iterated: the share whose last iteration contracted
        # the residual by 100 or more (Newton's quadratic end game).
        "fast_final_contraction_fraction": _fast_fraction(converged),
    }
    if converged and "discharge_rate" in converged[-1]:
        summary["final_discharge_rate"] = converged[-1]["discharge_rate"]
        summary["final_inflow_rate"] = converged[-1]["inflow_rate"]
    if comm.rank == 0:
        io.write_history(out, scene.output, record.history)
        io.write_json(out / "summary.json", summary)
        if scene.output.figures:
            io.plot_wall_pressure(out / "figures" / "wall_pressure.png", wall_rows, scene)
            if not scene.loading.quasi_static:
                from .figures import plot_discharge_figures
                plot_discharge_figures(out / "figures", wall_rows, record.history, scene)
    final = staged.succeed()
    log(f"{scene.name}: {record.steps} steps ({record.retries} retries), "
        f"{record.iterations} iterations, {record.jacobian_assemblies} Jacobian assemblies, "
        f"{record.factorisations} factorisations, {summary['runtime_s']:.1f} s; "
        f"equilibrium error {summary['equilibrium_error']:.2e}; output in {final}")
    return RunResult(final, summary, wall_rows, record.history, problem)


def _fast_fraction(steps: list[dict], below: float = 0.01) -> float:
    contractions = [h["last_contraction"] for h in steps if h["iterations"] > 0]
    if not contractions:
        return 1.0
    return sum(1 for c in contractions if c < below) / len(contractions)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="run.py", description="Simulate granular filling/discharge of a bin-hopper.")
    parser.add_argument("scene", help=f"a scene file or a built-in scene "
                        f"({', '.join(builtin_scenes())})")
    parser.add_argument("-o", "--output", help="output folder (default: results/SCENE)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a scene field, e.g. material.E=5e7")
    parser.add_argument("--petsc", default=None,
                        help='extra PETSc options, e.g. "-snes_linesearch_type bt -snes_monitor"')
    parser.add_argument("-q", "--quiet", action="store_true")
    parser.add_argument("--allow-script", action="store_true",
                        help="trust the scene's mesh.script (Python) and run it")
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD

    def fail(status, message):
        if comm.rank == 0:
            print(f"error: {message}", file=sys.stderr, flush=True)
        return status

    try:
        overrides = list(args.overrides)
        scene = load_scene(args.scene, overrides, allow_script=args.allow_script)
        if args.petsc is not None:
            petsc = f"{scene.solver.petsc} {args.petsc}".strip()
            scene = scene.replace(solver=dataclasses.replace(scene.solver, petsc=petsc))
        output = Path(args.output or Path("results") / scene.name)
        run_scene(scene, output, comm, quiet=args.quiet)
    except SceneError as err:
        return fail(2, str(err))
    except SolverError as err:
        return fail(1, str(err))
    return 0

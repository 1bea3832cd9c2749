"""Run a scene end to end and write the output contract; `run.py` is a thin layer over this.

    from hopper_fenicsx import load_scene, run_scene
    result = run_scene(load_scene("fill", ["material.E=5e7"]), "results/fill")
    result.summary["equilibrium_error"], result.wall_rows[:3]
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from mpi4py import MPI

from hopper_fenicsx.errors import SceneError, SolverError
from hopper_fenicsx.mesh.files import check_mesh_names, prepare_mesh_file, remove_made_mesh
from hopper_fenicsx.model.problem import Problem
from hopper_fenicsx.numerics.options import check_petsc_options
from hopper_fenicsx.numerics.time_stepping import Interrupted
from hopper_fenicsx.outputs import checkpoint, time_error
from hopper_fenicsx.outputs.run_folder import RunFolder
from hopper_fenicsx.run import companion, drive
from hopper_fenicsx.run.resume import check_resumable
from hopper_fenicsx.run.summary import end_state, error_line, summary_of
from hopper_fenicsx.scene.spec import Scene


@dataclass
class RunResult:
    directory: Path
    summary: dict
    wall_rows: list  # rank 0 only (empty elsewhere)
    history: list
    problem: Problem
    # time.error_estimate: {T: {wall: (s, p_n, tau)}}, the wall profiles' means over the
    # window before each estimate time (rank 0; time_error.WindowMeans.profiles)
    window_means: dict | None = None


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
    mesh_file = comm.bcast(mesh_file, root=0)
    try:
        if error is not None:
            raise error
        check_petsc_options(scene.solver)  # every rank: a throwaway solver on COMM_SELF
    except SceneError:
        if mesh_file is not None:  # a mesh made for a run that will not happen
            remove_made_mesh(scene, Path(mesh_file), comm)
        raise
    return Path(mesh_file)


def run_scene(scene: Scene, directory, comm=MPI.COMM_WORLD, quiet: bool = False,
              resume: bool = False, stop_requested=None, prune: bool = True) -> RunResult:
    """Run `scene` and write fields, wall pressures, history and summary into `directory`.

    Raises SceneError before anything is written, SolverError (after keeping the partial
    output as DIRECTORY.failed) if a step does not converge. `resume`: continue from the
    checkpoint of DIRECTORY.partial (a killed or interrupted run) or of DIRECTORY (a
    finished one, extended to this scene's t_end). `stop_requested()`: collective, a
    signal number once the run should stop after the current step (time_stepping.Interrupted).
    `prune`: leave out what the scene does not need (pruning.py; run.py --no-prune: False).
    """
    mesh_file = validate(scene, comm)
    try:
        return _run(scene, directory, comm, quiet, mesh_file, resume, stop_requested, prune)
    finally:
        remove_made_mesh(scene, mesh_file, comm)


def _run(scene, directory, comm, quiet, mesh_file, resume, stop_requested,
         prune) -> RunResult:
    log = drive.silent if quiet else drive.rank0_print(comm)
    start = time.perf_counter()
    preceding = None if resume else drive.preceding_scene(scene)  # a bad one fails up front
    if preceding is not None:
        check_petsc_options(preceding.solver)
    folder = RunFolder(directory, comm, resume=resume)
    problem, loop, extra, first = _begin(scene, folder, comm, log, quiet, mesh_file, resume,
                                         preceding, stop_requested, prune)
    folder.open(problem, extra, log)
    log(f"{scene.name}: {problem.dofs} velocity dofs on {comm.size} rank(s); "
        f"terms: {', '.join(problem.term_names())}")
    # time.error_estimate: this run's window means, for the companion at 2 dt to meet.
    means, on_step = None, None
    if scene.time.error_estimate:
        means = time_error.WindowMeans(companion.estimate_times(scene), dt=scene.time.dt)
        if comm.rank == 0 and "time_error_means" in extra:
            means.restore(extra["time_error_means"])
        on_step = companion.sampler(problem, folder.stations, means, comm)
        if not resume:
            on_step(0.0)

    def on_checkpoint(loop_state):
        folder.checkpoint(loop_state, {} if means is None else
                          {"time_error_means": means.state()})

    if scene.initial.from_scene and not resume:
        folder.output(0.0)  # the state the run starts from
    try:
        record = drive.drive(problem, scene.name, comm, quiet, stop_requested, log=log,
                             warnings=True, on_output=folder.output,
                             on_step=on_step, resume=loop, on_checkpoint=on_checkpoint)
        estimate = None if means is None else companion.time_error_estimate(
            scene, means, mesh_file, comm, log, quiet, stop_requested, first, prune)
    except Interrupted as stop:
        stop.directory = folder.interrupted(stop.history)
        raise
    except SolverError as err:
        last_good = getattr(err, "last_good_time", None)
        failed = folder.failed(last_good, getattr(err, "history", []))
        err.args = (f"{err.args[0]}; output up to the last good step (t = {last_good:.6g} s) "
                    f"is in {failed}",)
        raise
    folder.close_fields()
    summary = summary_of(problem, record, comm, start, end_state(problem, folder.wall_rows),
                         estimate)
    final = folder.finish(summary, record.history, summary.get("flow_pattern"))
    log(f"{scene.name}: {record.steps} steps ({record.retries} retries), "
        f"{record.iterations} iterations, {record.jacobian_assemblies} Jacobian assemblies, "
        f"{record.factorisations} factorisations, {summary['runtime_s']:.1f} s; "
        f"equilibrium error {summary['equilibrium_error']:.2e}; output in {final}")
    stated = error_line(summary)
    if stated:
        log(f"{scene.name}: {stated}")
    return RunResult(final, summary, folder.wall_rows, record.history, problem,
                     None if means is None or comm.rank != 0 else means.profiles())


def _begin(scene, folder, comm, log, quiet, mesh_file, resume, preceding, stop_requested,
           prune):
    """The run's problem and where it starts: (problem, loop state, checkpoint extra, the
    preceding scene's problem). A failure here leaves no output but DIR.failed for a failed
    preceding scene; nothing for an interruption or a scene error found on the mesh."""
    loop, extra, first = None, {}, None
    try:
        if resume:
            check_resumable(scene, folder.path)
            problem = drive.start(scene, comm, mesh_file, prune, initial_velocity=False)
            loop, extra = checkpoint.read(folder.path, problem)
            log(f"{scene.name}: resuming from step {loop['step']} (t = {loop['t']:.6g} s)")
        else:
            if preceding is not None:
                first = drive.run_preceding(preceding, scene.name, mesh_file, comm, log,
                                            quiet, stop_requested, prune)
            problem = drive.start(scene, comm, mesh_file, prune, first)
    except SolverError:
        folder.fail_early()
        raise
    except Interrupted as stop:  # during the initial state: nothing to resume from
        folder.discard()
        stop.args = (f"interrupted in the initial state ('{preceding.name}') at t = "
                     f"{stop.t:.6g} s",)
        stop.directory = None
        raise
    except SceneError:
        if not resume:
            folder.discard()  # e.g. an initial velocity that is not finite on the mesh
        raise
    return problem, loop, extra, first

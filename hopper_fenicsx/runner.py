"""Run a scene end to end and write the output contract; `run.py` is a thin layer over this.

    from hopper_fenicsx import load_scene, run_scene
    result = run_scene(load_scene("fill", ["material.E=5e7"]), "results/fill")
    result.summary["equilibrium_error"], result.wall_rows[:3]
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from mpi4py import MPI

from . import blas, compat, design, io
from .errors import SceneError, SolverError
from .launcher import FORWARDED, LAUNCHED
from .problem import Problem, check_mesh_names, prepare_mesh_file
from .scene import Scene, builtin_scenes, load_scene
from .progress import Progress
from . import checkpoint, known_errors, time_error
from .solver import Interrupted, check_petsc_options, line_search_for, simulate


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


def _rank0_print(comm):
    def log(*args, **kwargs):
        if comm.rank == 0:
            print(*args, **kwargs, flush=True)
    return log


class StopOnSignals:
    """SIGINT and SIGTERM ask the run to stop after the step in progress; calling the
    object (collective) tells every rank the same: the signal's number, or 0. SIGUSR2 is
    the launcher's Ctrl-C (`run.py -n N`, hopper_fenicsx.launcher: mpirun forwards it, not
    SIGINT) and counts as SIGINT.

    gmsh takes Python's SIGINT handler over when it is imported (4.8) or initialised
    (4.13) and puts back another one afterwards, so the handlers are armed again once the
    meshes are read, just before a time loop starts."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, FORWARDED)

    def __init__(self, comm):
        self.comm, self.number, self.previous = comm, 0, {}

    def _handler(self, number, frame):
        self.number = self.number or int(signal.SIGINT if number == FORWARDED else number)

    def arm(self) -> None:
        for number in self.SIGNALS:
            previous = signal.signal(number, self._handler)
            self.previous.setdefault(number, previous)

    def disarm(self) -> None:
        for number, handler in self.previous.items():
            signal.signal(number, handler)
        self.previous = {}

    def __call__(self) -> int:
        return self.comm.allreduce(self.number, op=MPI.MAX)


def _arm(stop_requested) -> None:
    if hasattr(stop_requested, "arm"):
        stop_requested.arm()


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
    mesh_file = comm.bcast(mesh_file, root=0)
    try:
        if error is not None:
            raise error
        check_petsc_options(scene.solver)  # every rank: a throwaway solver on COMM_SELF
    except SceneError:
        if mesh_file is not None:  # a mesh made for a run that will not happen
            _remove_made_mesh(scene, Path(mesh_file), comm)
        raise
    return Path(mesh_file)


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
    # The state is laid out on this scene's spaces: the velocity degree carries over too.
    material = dataclasses.replace(scene.material, viscosity=first.material.viscosity)
    solver = dataclasses.replace(first.solver, degree=scene.solver.degree)
    return first.replace(geometry=scene.geometry, mesh=scene.mesh, material=material,
                         solver=solver, base_dir=scene.base_dir)


def _run_preceding(first: Scene, name: str, mesh_file: Path, comm, log,
                   quiet: bool = False, stop_requested=None, prune: bool = True) -> Problem:
    """Run the preceding scene `first` in memory; its problem's mesh and state seed the
    run of scene `name`."""
    problem = Problem(first, comm, mesh_file=mesh_file, prune=prune)
    problem.apply_initial_velocity()
    log(f"{name}: initial state from '{first.name}' ({problem.dofs} velocity dofs)")
    try:
        progress = _progress(f"{first.name} (initial state)", first.time.t_end, comm, quiet)
        _arm(stop_requested)
        record = simulate(problem, log=lambda *a, **k: None, progress=progress,
                          stop_requested=stop_requested)
        if progress is not None:
            progress.close()
    except SolverError as err:
        err.args = (f"initial state ('{first.name}'): {err.args[0]}",)
        raise
    log(f"{first.name}: {record.steps} steps, {record.iterations} iterations, "
        f"{record.runtime_s:.1f} s")
    return problem


def _error_line(summary: dict) -> str:
    """The run's stated errors in a line (summary.json's `time_error_estimate` and
    `study_errors`), or ''."""
    parts = []
    estimate = summary.get("time_error_estimate") or {}
    if "segment_normal" in estimate:
        parts.append(f"time error (companion at dt = {estimate['companion_dt']:g} s) "
                     f"{100 * estimate['segment_normal']:.2g}% in segment forces, "
                     f"{100 * estimate['profile']:.2g}% in profiles")
    study = summary.get("study_errors") or {}
    known = [f"{kind} {100 * study[kind]['segment_normal']:.2g}% / "
             f"{100 * study[kind]['profile']:.2g}%" for kind in ("spatial", "temporal")
             if study.get(kind)]
    if known:
        parts.append("the work-precision study's error for this mesh and step (segment "
                     f"forces / profiles): {', '.join(known)}")
    return "; ".join(parts)


def _estimate_times(scene: Scene) -> list[float]:
    """The times a time-error estimate is stated at: the output times of the run, and its
    end."""
    end = scene.time.t_end
    return sorted({t for t in scene.output.times if 0 < t < end * (1 + 1e-12)} | {end})


def _sampler(problem, stations, means, comm):
    """on_step for simulate: the committed state's wall stations into `means` (rank 0)
    at the steps its windows need. Collective: every rank decides alike from t."""
    def on_step(t):
        if not means.wants(t):
            return
        with problem.committed_state():
            rows = stations.rows(t)
        if comm.rank == 0:
            means.add(t, rows)
    return on_step


def _time_error_estimate(scene, means, mesh_file, comm, log, quiet, stop_requested,
                         first, prune: bool = True) -> dict:
    """time.error_estimate: the companion run at 2 dt from the same initial state (the
    preceding scene's, rerun if this run was resumed), in memory, and the estimate
    (time_error.estimate); on rank 0. A companion that fails is reported, not fatal."""
    dt = 2 * scene.time.dt
    twin = scene.replace(time=dataclasses.replace(scene.time, dt=dt, error_estimate=False))
    label = f"{scene.name} (time-error companion, dt = {dt:g} s)"
    try:
        preceding = _preceding_scene(twin)
        if preceding is not None and first is None:
            first = _run_preceding(preceding, label, mesh_file, comm, log, quiet,
                                   stop_requested, prune)
        problem = Problem(twin, comm, mesh_file=mesh_file, prune=prune,
                          mesh=None if first is None else (first.mesh, first.facet_tags))
        if first is not None:
            problem.load_state(first)
        problem.apply_initial_velocity()
        twin_means = time_error.WindowMeans(means.times, dt=dt)
        on_step = _sampler(problem, io.WallStations(problem), twin_means, comm)
        on_step(0.0)
        progress = _progress(label, twin.time.t_end, comm, quiet)
        _arm(stop_requested)
        record = simulate(problem, log=lambda *a, **k: None, progress=progress,
                          on_step=on_step, stop_requested=stop_requested)
        if progress is not None:
            progress.close()
    except SolverError as err:
        log(f"{label}: failed, no estimate: {err.args[0]}")
        return {"failed": str(err.args[0])[:300], "companion_dt": dt}
    log(f"{label}: {record.steps} steps, {record.iterations} iterations, "
        f"{record.runtime_s:.1f} s")
    if comm.rank != 0:
        return {}
    return {**time_error.estimate(means.profiles(), twin_means.profiles()),
            "companion_dt": dt, "window_s": means.window}


def run_scene(scene: Scene, directory, comm=MPI.COMM_WORLD, quiet: bool = False,
              resume: bool = False, stop_requested=None, prune: bool = True) -> RunResult:
    """Run `scene` and write fields, wall pressures, history and summary into `directory`.

    Raises SceneError before anything is written, SolverError (after keeping the partial
    output as DIRECTORY.failed) if a step does not converge. `resume`: continue from the
    checkpoint of DIRECTORY.partial (a killed or interrupted run) or of DIRECTORY (a
    finished one, extended to this scene's t_end). `stop_requested()`: collective, a
    signal number once the run should stop after the current step (solver.Interrupted).
    `prune`: leave out what the scene does not need (pruning.py; run.py --no-prune: False).
    """
    mesh_file = validate(scene, comm)
    try:
        return _run(scene, directory, comm, quiet, mesh_file, resume, stop_requested, prune)
    finally:
        _remove_made_mesh(scene, mesh_file, comm)


def _remove_made_mesh(scene: Scene, mesh_file: Path, comm) -> None:
    """A mesh made for this run (not a stored or user file) goes with it."""
    if comm.rank == 0 and scene.mesh_path() is None and \
            mesh_file.parent.name.startswith("hopper-mesh-"):
        shutil.rmtree(mesh_file.parent, ignore_errors=True)


def _run(scene, directory, comm, quiet, mesh_file, resume, stop_requested,
         prune) -> RunResult:
    log = (lambda *a, **k: None) if quiet else _rank0_print(comm)
    start = time.perf_counter()
    preceding = None if resume else _preceding_scene(scene)  # a bad one fails up front
    if preceding is not None:
        check_petsc_options(preceding.solver)
    staged = io.StagedDirectory(Path(directory), comm, resume=resume)
    out = staged.path
    loop, extra, first = None, {}, None
    try:
        if resume:
            _check_resumable(scene, out)
            problem = Problem(scene, comm, mesh_file=mesh_file, prune=prune)
            loop, extra = checkpoint.read(out, problem)
            log(f"{scene.name}: resuming from step {loop['step']} (t = {loop['t']:.6g} s)")
        elif preceding is not None:
            first = _run_preceding(preceding, scene.name, mesh_file, comm, log, quiet,
                                   stop_requested, prune)
            problem = Problem(scene, comm, mesh_file=mesh_file, prune=prune,
                              mesh=(first.mesh, first.facet_tags))
            problem.load_state(first)
        else:
            problem = Problem(scene, comm, mesh_file=mesh_file, prune=prune)
        if not resume:
            problem.apply_initial_velocity()  # after load_state: it replaces the rest state
    except SolverError:
        staged.fail()
        raise
    except Interrupted as stop:  # during the initial state: nothing to resume from
        staged.discard()
        stop.args = (f"interrupted in the initial state ('{preceding.name}') at t = "
                     f"{stop.t:.6g} s",)
        stop.directory = None
        raise
    except SceneError:
        if not resume:
            staged.discard()  # e.g. an initial velocity that is not finite on the mesh
        raise
    if comm.rank == 0:
        (out / "scene.toml").write_text(scene.to_toml())
    log(f"{scene.name}: {problem.dofs} velocity dofs on {comm.size} rank(s); "
        f"terms: {', '.join(problem.term_names())}")

    fields = None
    if scene.output.xdmf:
        fields = io.FieldWriter(problem, out / "fields.xdmf", append=bool(extra.get("written")),
                                log=log)
    stations = io.WallStations(problem)
    wall_rows: list = extra.get("wall_rows", [])
    reaction_rows: list = extra.get("reaction_rows", [])
    written = extra.get("written", [])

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

    # time.error_estimate: this run's window means, for the companion at 2 dt to meet.
    means, on_step = None, None
    if scene.time.error_estimate:
        means = time_error.WindowMeans(_estimate_times(scene), dt=scene.time.dt)
        if comm.rank == 0 and "time_error_means" in extra:
            means.restore(extra["time_error_means"])
        on_step = _sampler(problem, stations, means, comm)
        if not resume:
            on_step(0.0)

    def on_checkpoint(loop_state):
        state = {"wall_rows": wall_rows, "reaction_rows": reaction_rows, "written": written}
        if means is not None:
            state["time_error_means"] = means.state()
        checkpoint.write(out, problem, loop_state, state if comm.rank == 0 else {})

    if scene.initial.from_scene and not resume:
        on_output(0.0)  # the state the run starts from
    progress = _progress(scene.name, scene.time.t_end, comm, quiet)
    if progress is not None:
        log = progress.message  # a retry's line goes above the live progress line
    _arm(stop_requested)  # after every mesh read (see StopOnSignals)
    try:
        shout = _rank0_print(comm)

        def warn(line):  # shown even with -q (which has no live line to write above)
            if progress is not None:
                progress.message(f"warning: {line}")
            else:
                shout(f"warning: {line}", file=sys.stderr)
        record = simulate(problem, on_output=on_output, log=log, progress=progress,
                          warn=warn, on_step=on_step,
                          resume=loop, on_checkpoint=on_checkpoint,
                          stop_requested=stop_requested)
        if progress is not None:
            progress.close()
        time_error_estimate = None
        if means is not None:
            time_error_estimate = _time_error_estimate(scene, means, mesh_file, comm, log,
                                                       quiet, stop_requested, first, prune)
    except Interrupted as stop:
        if progress is not None:
            progress.close()
        if fields is not None:
            fields.close()
        if comm.rank == 0:
            io.write_history(out, scene.output, stop.history)
        stop.directory = out
        raise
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
        flow = None
        if not scene.loading.quasi_static and design.applies(scene):
            from .flow_pattern import flow_pattern
            last = max((r["time"] for r in wall_rows), default=None)
            flow = flow_pattern(problem, [r for r in wall_rows if r["time"] == last])
    momentum_rate = problem.momentum_rate_vertical()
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
        # The step's momentum balance: what the boundaries carry is the weight plus the
        # rate of vertical momentum (a discharge that is still speeding up or slowing
        # down; zero at rest and in quasi-static scenes).
        "momentum_rate_vertical": momentum_rate,
        "equilibrium_error": abs(total - weight - momentum_rate) / weight if weight > 0
        else 0.0,
        "dolfinx_version": compat.DOLFINX_VERSION, "terms": problem.term_names(),
        # What the scene left out and why (pruning.py); with --no-prune, what was kept in
        # at a zero coefficient.
        "pruned": problem.plan.prune,
        "left_out": {p.name: p.reason for p in problem.plan.left_out()},
        "kept_at_zero": {p.name: p.reason for p in problem.plan.kept_at_zero()},
        "velocity_degree": scene.solver.degree,
        # The BLAS that PETSc and MUMPS run on here (the factorisations' speed: OpenBLAS is
        # 2.5-4x faster than the reference BLAS at 2e5 dofs and above).
        "blas": blas.in_use(),
        "line_search": line_search_for(problem),
        # Of the converged steps that iterated: the share whose last iteration contracted
        # the residual by 100 or more (Newton's quadratic end game).
        "fast_final_contraction_fraction": _fast_fraction(converged),
    }
    if converged and "discharge_rate" in converged[-1]:
        summary["final_discharge_rate"] = converged[-1]["discharge_rate"]
        summary["final_inflow_rate"] = converged[-1]["inflow_rate"]
    if time_error_estimate is not None:
        summary["time_error_estimate"] = time_error_estimate
    if flow is not None:
        summary["flow_pattern"] = flow
    # The work-precision study's errors for this mesh, degree and dt, where it studied
    # this scene (known_errors); null where it did not.
    summary["study_errors"] = known_errors.lookup(scene)
    if comm.rank == 0:
        io.write_history(out, scene.output, record.history)
        io.write_json(out / "summary.json", summary)
        if scene.output.figures:
            io.plot_wall_pressure(out / "figures" / "wall_pressure.png", wall_rows, scene)
            if not scene.loading.quasi_static:
                from .figures import plot_discharge_figures
                plot_discharge_figures(out / "figures", wall_rows, record.history, scene)
        design.write_report(out, scene, wall_rows, figure=scene.output.figures, flow=flow)
    final = staged.succeed()
    log(f"{scene.name}: {record.steps} steps ({record.retries} retries), "
        f"{record.iterations} iterations, {record.jacobian_assemblies} Jacobian assemblies, "
        f"{record.factorisations} factorisations, {summary['runtime_s']:.1f} s; "
        f"equilibrium error {summary['equilibrium_error']:.2e}; output in {final}")
    stated = _error_line(summary)
    if stated:
        log(f"{scene.name}: {stated}")
    return RunResult(final, summary, wall_rows, record.history, problem,
                     None if means is None or comm.rank != 0 else means.profiles())


def _flat(data: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def _check_resumable(scene: Scene, directory: Path) -> None:
    """The scene to resume must be the checkpoint's, up to its end time and its output
    settings (which may grow: a finished run extended to a later t_end)."""
    import tomllib
    try:
        stored = tomllib.loads((directory / "scene.toml").read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise SceneError("--resume", f"{directory} holds no readable scene.toml: "
                         f"{' '.join(str(err).split())}") from None
    free = ("time.t_end", "output.")
    ours, theirs = (_flat(d) for d in (tomllib.loads(scene.to_toml()), stored))
    differ = sorted(k for k in set(ours) | set(theirs)
                    if ours.get(k) != theirs.get(k) and not k.startswith(free))
    if differ:
        raise SceneError("--resume", f"the scene differs from the checkpoint's in "
                         f"{', '.join(differ)} (only time.t_end and [output] may change)")


def _fast_fraction(steps: list[dict], below: float = 0.01) -> float:
    contractions = [h["last_contraction"] for h in steps if h["iterations"] > 0]
    if not contractions:
        return 1.0
    return sum(1 for c in contractions if c < below) / len(contractions)


def _command_prefix(comm) -> list[str]:
    """How this run was started, for the line that says how to continue it."""
    if comm.size == 1:
        return ["run.py"]
    if os.environ.get(LAUNCHED) == str(comm.size):
        return ["run.py", "-n", str(comm.size)]
    return ["mpirun", "-n", str(comm.size), "run.py"]


def _explain(scene: Scene, comm, prune: bool) -> int:
    """run.py SCENE --explain: the scene's problem built (mesh, spaces, forms), described,
    not solved; nothing is written."""
    from .explain import explain
    mesh_file = validate(scene, comm)
    preceding = _preceding_scene(scene)
    try:
        text = explain(scene, comm, mesh_file, prune, preceding.name if preceding else None)
    finally:
        _remove_made_mesh(scene, mesh_file, comm)
    if comm.rank == 0:
        print(text, end="", flush=True)
    return 0


def main(argv=None) -> int:
    given = list(sys.argv[1:] if argv is None else argv)
    if given[:1] == ["study"]:  # run.py study NAME ...: hopper_fenicsx.studies
        from .studies import main as study_main
        return study_main(given[1:])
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
    parser.add_argument("--resume", action="store_true",
                        help="continue from the checkpoint in OUTPUT.partial (a killed or "
                        "interrupted run) or OUTPUT (a finished one, to a later t_end)")
    parser.add_argument("--allow-script", action="store_true",
                        help="trust the scene's mesh.script (Python) and run it")
    parser.add_argument("--explain", action="store_true",
                        help="print what the run is made of and what it leaves out, and "
                        "stop (nothing is solved or written)")
    parser.add_argument("--no-prune", dest="prune", action="store_false",
                        help="keep every piece of the model, at zero where the scene's "
                        "coefficient is zero (to measure what pruning saves)")
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD

    def fail(status, message):
        if comm.rank == 0:
            print(f"error: {message}", file=sys.stderr, flush=True)
        return status

    stop_requested = StopOnSignals(comm)
    stop_requested.arm()
    try:
        overrides = list(args.overrides)
        scene = load_scene(args.scene, overrides, allow_script=args.allow_script)
        if args.petsc is not None:
            petsc = f"{scene.solver.petsc} {args.petsc}".strip()
            scene = scene.replace(solver=dataclasses.replace(scene.solver, petsc=petsc))
        if args.explain:
            return _explain(scene, comm, args.prune)
        output = Path(args.output or Path("results") / scene.name)
        run_scene(scene, output, comm, quiet=args.quiet, resume=args.resume,
                  stop_requested=stop_requested, prune=args.prune)
    except SceneError as err:
        return fail(2, str(err))
    except SolverError as err:
        return fail(1, str(err))
    except Interrupted as stop:
        name = signal.Signals(stop.signal_number).name
        if stop.directory is None:
            return fail(128 + stop.signal_number, f"{name}: {stop}; nothing was written")
        given = list(sys.argv[1:] if argv is None else argv)
        command = shlex.join([*_command_prefix(comm), *given]
                             + ([] if args.resume else ["--resume"]))
        return fail(128 + stop.signal_number,
                    f"{name}: {stop}; the output so far and a checkpoint are in "
                    f"{stop.directory}; continue with: {command}")
    finally:
        stop_requested.disarm()
    return 0

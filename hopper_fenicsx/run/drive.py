"""One simulation in memory, the same for a run, the scene it starts from and its
time-error companion: the problem built (on another's mesh and from its end state, if
given), its initial velocity, rank 0's progress line, the time loop."""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from hopper_fenicsx.errors import SceneError, SolverError
from hopper_fenicsx.model import state as problem_state
from hopper_fenicsx.model.problem import Problem
from hopper_fenicsx.numerics.time_stepping import RunRecord, simulate
from hopper_fenicsx.outputs.progress import Progress
from hopper_fenicsx.scene.spec import Scene, load_scene


def silent(*args, **kwargs) -> None:
    pass


def rank0_print(comm):
    def log(*args, **kwargs):
        if comm.rank == 0:
            print(*args, **kwargs, flush=True)
    return log


def start(scene: Scene, comm, mesh_file: Path, prune: bool, first: Problem | None = None,
          initial_velocity: bool = True) -> Problem:
    """`scene`'s problem, on `first`'s mesh and from its end state when given."""
    problem = Problem(scene, comm, mesh_file=mesh_file, prune=prune,
                      mesh=None if first is None else (first.mesh, first.facet_tags))
    if first is not None:
        problem_state.load_state(problem, first)
    if initial_velocity:
        # after load_state: it replaces the rest state
        problem_state.apply_initial_velocity(problem)
    return problem


def drive(problem: Problem, label: str, comm, quiet: bool, stop_requested=None,
          log=silent, warnings: bool = False, **loop) -> RunRecord:
    """The time loop of `problem` with rank 0's progress line `label` (none when quiet);
    a `log` other than silent writes above the live line; `warnings`: what a user must see
    even with -q is shown, above the live line or on stderr. `loop`: simulate's hooks."""
    progress = None if quiet or comm.rank != 0 else Progress(label, problem.scene.time.t_end)
    if progress is not None and log is not silent:
        log = progress.message  # a retry's line goes above the live progress line
    if warnings:
        shout = rank0_print(comm)

        def warn(line):
            if progress is not None:
                progress.message(f"warning: {line}")
            else:
                shout(f"warning: {line}", file=sys.stderr)
        loop["warn"] = warn
    if hasattr(stop_requested, "arm"):
        stop_requested.arm()  # after every mesh read: gmsh takes SIGINT over
    try:
        return simulate(problem, log=log, progress=progress, stop_requested=stop_requested,
                        **loop)
    finally:
        if progress is not None:
            progress.close()


def preceding_scene(scene: Scene) -> Scene | None:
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
    # on this scene's mesh, with its material (but its own rate law: a quasi-static fill's
    # velocity is a loading rate, not a flow), and keeps its own loading, walls and solver.
    # The state is laid out on this scene's spaces and in equilibrium in its discrete form:
    # the velocity degree, the volumetric form (B-bar or not) and the walls' stiffnesses
    # carry over too (the wall pressure is the normal penalty times the fill's gap).
    own = first.material
    material = dataclasses.replace(scene.material, viscosity=own.viscosity, viscous=own.viscous,
                                   viscous_parameters=own.viscous_parameters)
    solver = dataclasses.replace(first.solver, degree=scene.solver.degree,
                                 volumetric=scene.solver.volumetric,
                                 penalty=scene.solver.penalty,
                                 stick_penalty=scene.solver.stick_penalty)
    return first.replace(geometry=scene.geometry, mesh=scene.mesh, material=material,
                         solver=solver, base_dir=scene.base_dir)


def run_preceding(first: Scene, name: str, mesh_file: Path, comm, log, quiet: bool = False,
                  stop_requested=None, prune: bool = True) -> Problem:
    """Run the preceding scene `first` in memory; its problem's mesh and state seed the
    run of scene `name`."""
    problem = start(first, comm, mesh_file, prune)
    log(f"{name}: initial state from '{first.name}' ({problem.dofs} velocity dofs)")
    try:
        record = drive(problem, f"{first.name} (initial state)", comm, quiet, stop_requested)
    except SolverError as err:
        err.args = (f"initial state ('{first.name}'): {err.args[0]}",)
        raise
    log(f"{first.name}: {record.steps} steps, {record.iterations} iterations, "
        f"{record.runtime_s:.1f} s")
    return problem

"""run.py's command line: a scene's run, `--explain`, `run.py study NAME`, the signals that
stop a run after its step in progress, and the exit statuses (2: the scene, 1: a step, 128+N:
a signal)."""
from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import signal
import sys
from pathlib import Path

from mpi4py import MPI

from hopper_fenicsx.cli.launcher import FORWARDED, LAUNCHED
from hopper_fenicsx.errors import SceneError, SolverError
from hopper_fenicsx.mesh import files
from hopper_fenicsx.numerics.time_stepping import Interrupted
from hopper_fenicsx.run import drive, runner
from hopper_fenicsx.scene.spec import Scene, builtin_scenes, load_scene


class StopOnSignals:
    """SIGINT and SIGTERM ask the run to stop after the step in progress; calling the
    object (collective) tells every rank the same: the signal's number, or 0. SIGUSR2 is
    the launcher's Ctrl-C (`run.py -n N`, hopper_fenicsx.cli.launcher: mpirun forwards it, not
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
    from hopper_fenicsx.cli.explain import explain
    mesh_file = runner.validate(scene, comm)
    preceding = drive.preceding_scene(scene)
    try:
        text = explain(scene, comm, mesh_file, prune, preceding.name if preceding else None)
    finally:
        files.remove_made_mesh(scene, mesh_file, comm)
    if comm.rank == 0:
        print(text, end="", flush=True)
    return 0


def main(argv=None) -> int:
    given = list(sys.argv[1:] if argv is None else argv)
    if given[:1] == ["study"]:  # run.py study NAME ...: hopper_fenicsx.studies
        from hopper_fenicsx.studies import main as study_main
        return study_main(given[1:])
    from hopper_fenicsx.studies import STUDIES
    parser = argparse.ArgumentParser(
        prog="run.py", description="Simulate granular filling/discharge of a bin-hopper.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="other entry points:\n"
               "  run.py -n N ARGS...        ARGS on N MPI ranks (mpirun; Ctrl-C stops cleanly)\n"
               "  run.py study NAME ARGS...  a study: " + ", ".join(STUDIES)
               + " (run.py study --help)")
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
        runner.run_scene(scene, output, comm, quiet=args.quiet, resume=args.resume,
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

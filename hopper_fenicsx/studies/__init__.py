"""Studies: scripted sets of runs with their own outputs, the same from the command line
(`run.py study NAME ...`) and from Python (each module's `run_study`).

A study is registered here by name; adding one touches this registry and its own module.
"""
from __future__ import annotations

import importlib
import sys

# name -> module (imported on use: a study pulls in dolfinx and matplotlib)
STUDIES = {"work-precision": "work_precision", "stability": "stability",
           "flow-pattern": "flow_pattern"}
SUMMARIES = {"work-precision": "error against run time over mesh, degree, dt and solver",
             "stability": "the stability atlas: stiff and extreme scenes, each checked",
             "flow-pattern": "mass or funnel flow over hopper angle and wall friction"}


def folder_in_use(output) -> str | None:
    """The one-line refusal for a study's `-o` that exists and is not an empty folder (a
    study never writes into, or replaces, a folder that holds anything); None if free."""
    from pathlib import Path
    output = Path(output)
    if output.exists() and (not output.is_dir() or any(output.iterdir())):
        return (f"error: -o: {output} exists and is not an empty folder; a study writes "
                "into a new or empty folder")
    return None


def main(argv: list[str]) -> int:
    """`run.py study NAME [ARGS]`: the named study's own command line."""
    if argv[:1] in (["-h"], ["--help"]):
        from mpi4py import MPI
        if MPI.COMM_WORLD.rank == 0:
            print("usage: run.py [-n N] study NAME [ARGS...]\n\nstudies (run.py study NAME "
                  "--help for each one's arguments):")
            for name, summary in SUMMARIES.items():
                print(f"  {name:16s}{summary}")
        return 0
    if not argv or argv[0] not in STUDIES:
        from mpi4py import MPI
        names = ", ".join(STUDIES)
        given = f"'{argv[0]}' is not a study" if argv else "a study name is needed"
        if MPI.COMM_WORLD.rank == 0:
            print(f"error: study: {given} (one of {names})", file=sys.stderr, flush=True)
        return 2
    module = importlib.import_module(f"{__name__}.{STUDIES[argv[0]]}")
    return module.main(argv[1:])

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


def main(argv: list[str]) -> int:
    """`run.py study NAME [ARGS]`: the named study's own command line."""
    if not argv or argv[0] not in STUDIES:
        from mpi4py import MPI
        names = ", ".join(STUDIES)
        given = f"'{argv[0]}' is not a study" if argv else "a study name is needed"
        if MPI.COMM_WORLD.rank == 0:
            print(f"error: study: {given} (one of {names})", file=sys.stderr, flush=True)
        return 2
    module = importlib.import_module(f"{__name__}.{STUDIES[argv[0]]}")
    return module.main(argv[1:])

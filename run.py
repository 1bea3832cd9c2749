#!/usr/bin/python3
"""Command line: run.py SCENE [-o DIR] [--set KEY=VALUE ...] [--petsc "..."], or
run.py study NAME [...] (hopper_fenicsx.studies: work-precision, stability, flow-pattern);
`run.py -n N ...` runs either on N MPI ranks (hopper_fenicsx.cli.launcher: mpirun, with a clean
Ctrl-C)."""
import os
import sys

from hopper_fenicsx.cli.launcher import launch, split_ranks

if __name__ == "__main__":
    try:
        ranks, rest = split_ranks(sys.argv[1:])
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    if ranks is not None and not {"-h", "--help"} & set(rest):  # help needs no ranks
        sys.exit(launch(ranks, rest, os.path.abspath(__file__)))
    from hopper_fenicsx.cli.main import main  # MPI starts here, in the ranks only
    sys.exit(main(rest))

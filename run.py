#!/usr/bin/python3
"""Command line: run.py SCENE [-o DIR] [--set KEY=VALUE ...] [--petsc "..."], or
run.py study NAME [...] (hopper_fenicsx.studies: work-precision)."""
import sys

from hopper_fenicsx.runner import main

if __name__ == "__main__":
    sys.exit(main())

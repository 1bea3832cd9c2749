#!/usr/bin/python3
"""Command line: run.py SCENE [-o DIR] [--set KEY=VALUE ...] [--petsc "..."]."""
import sys

from hopper_fenicsx.runner import main

if __name__ == "__main__":
    sys.exit(main())

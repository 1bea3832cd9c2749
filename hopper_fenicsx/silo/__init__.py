"""Silo engineering: closed forms, wall measures, the flow pattern and the EN 1991-4 design
check."""

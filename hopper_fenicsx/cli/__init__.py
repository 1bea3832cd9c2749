"""run.py's command line, the mpirun launcher and --explain."""

"""Shared fixtures. Tests marked `parallel` also run under `mpirun -n 2`; they are
collective and their assertions hold on every rank."""
import gc
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")
if os.geteuid() == 0:  # the tests that start mpirun themselves (as the Makefile allows it)
    os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")

from hopper_fenicsx.scene.spec import SolverSpec  # noqa: E402

# The force tolerance (of the weight) every default run solves to; no built-in scene sets
# its own. Tests that compare two solves bound their difference by multiples of it.
SOLVER_ATOL = SolverSpec().atol


def pytest_configure(config):
    """Under mpirun every rank is its own pytest. Rank 0 keeps pytest's numbered temporary
    folders; the others get one made here (removed at exit), so that two ranks never
    prune the numbered folders at once (which warned of a folder emptied under the other)."""
    rank = int(os.environ.get("OMPI_COMM_WORLD_RANK", os.environ.get("PMI_RANK", "0")))
    if rank > 0 and not config.option.basetemp:
        import atexit
        config.option.basetemp = tempfile.mkdtemp(prefix=f"hopper-pytest-rank{rank}-")
        atexit.register(shutil.rmtree, config.option.basetemp, True)


@pytest.fixture(scope="session")
def comm():
    from mpi4py import MPI
    return MPI.COMM_WORLD


@pytest.fixture(scope="module")
def shared_dir(comm):
    """A folder all ranks agree on (rank 0 makes it, and removes it after the module)."""
    path = Path(comm.bcast(tempfile.mkdtemp(prefix="hopper-test-") if comm.rank == 0 else None,
                           root=0))
    yield path
    comm.Barrier()
    if comm.rank == 0:
        shutil.rmtree(path, ignore_errors=True)


def station_pressures(rows, wall: str, t: float, column: str = "p_n"):
    """(positions, p_n) of one wall at time t, sorted by position. Positions are rounded:
    nodes at equal arc length have no order, and a coordinate that should be 0 can come out
    as +-1e-18 depending on the run."""
    table = sorted((round(r["x"], 9) + 0.0, round(r["y"], 9) + 0.0, r[column]) for r in rows
                   if r["wall"] == wall and abs(r["time"] - t) < 1e-9)
    return [p[:2] for p in table], np.array([p[2] for p in table])


@pytest.fixture(autouse=True)
def collective_teardown(request):
    """PETSc objects are collective: collect garbage on every rank together."""
    yield
    if "comm" in request.fixturenames or request.node.get_closest_marker("parallel"):
        from mpi4py import MPI
        gc.collect()
        MPI.COMM_WORLD.Barrier()


@pytest.fixture(scope="session")
def run_cli():
    """run.py in a fresh interpreter: (status, stdout, stderr)."""
    import subprocess

    def run(*args, mpi_ranks: int = 0, timeout: int = 600):
        command = ["/usr/bin/python3", str(ROOT / "run.py"), *map(str, args)]
        if mpi_ranks:
            command = ["mpirun", "-n", str(mpi_ranks), *command]
        env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1",
               "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1", "OMPI_MCA_rmaps_base_oversubscribe": "1"}
        for key in [k for k in env if k.startswith(("OMPI_COMM_WORLD", "PMIX_", "PMI_"))]:
            env.pop(key)  # a child mpirun must not think it is part of ours
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                              cwd=ROOT, env=env)
        return done.returncode, done.stdout, done.stderr
    return run

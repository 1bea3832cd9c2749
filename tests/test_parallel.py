"""Serial and `mpirun -n 2` runs give the same wall pressures (the fill, and a short
discharge), and only rank 0 prints."""
import numpy as np

from conftest import SOLVER_ATOL
from hopper_fenicsx.outputs.io import read_csv


def test_two_ranks_match_serial(tmp_path, run_cli):
    results = {}
    for ranks in (0, 2):
        out = tmp_path / f"ranks{ranks}"
        status, stdout, stderr = run_cli("fill", "-o", out, mpi_ranks=ranks)
        assert status == 0, stderr
        results[ranks] = (read_csv(out / "wall_pressure.csv"), stdout)
    serial, parallel = results[0][0], results[2][0]
    assert len(serial) == len(parallel) > 100
    key = lambda r: (r["wall"], round(r["x"], 9), round(r["y"], 9))  # noqa: E731
    serial, parallel = sorted(serial, key=key), sorted(parallel, key=key)
    p_serial = np.array([r["p_n"] for r in serial])
    p_parallel = np.array([r["p_n"] for r in parallel])
    assert [key(r) for r in serial] == [key(r) for r in parallel]
    difference = np.max(np.abs(p_parallel - p_serial)) / np.max(np.abs(p_serial))
    assert difference < 1e-6
    # Rank 0 alone prints: the final progress line and the summary line appear once.
    # (mpirun gives the ranks a terminal, but its own stdout is a pipe here: the log form.)
    for log in (results[0][1], results[2][1]):
        lines = log.replace("\x1b[K", "").splitlines()
        assert sum(l.startswith("fill: 100.0%  t = 1 / 1 s  step 10") for l in lines) == 1
        assert sum(l.startswith("fill: 10 steps (0 retries)") for l in lines) == 1


def test_discharge_two_ranks_match_serial(tmp_path, run_cli):
    """Ten discharge steps after the gate opens: the frozen-Jacobian GMRES, the return maps,
    the stress convection across the process boundary, all to solver tolerance: both stop at
    solver.atol of the weight, which left the pressures 1.6 atol of the largest apart
    (measured 1.57e-5 at atol 1e-5 on a fresh Debian 12 clone; other runs under 1e-5):
    bound 10 atol."""
    pressures = {}
    for ranks in (0, 2):
        out = tmp_path / f"discharge{ranks}"
        status, _, stderr = run_cli("discharge", "-o", out, "--set=time.dt=0.004",
                                    "--set=time.t_end=0.04", "--set=output.times=[]",
                                    mpi_ranks=ranks)
        assert status == 0, stderr
        rows = [r for r in read_csv(out / "wall_pressure.csv") if r["time"] > 0]
        rows.sort(key=lambda r: (r["wall"], round(r["x"], 9), round(r["y"], 9)))
        pressures[ranks] = np.array([r["p_n"] for r in rows])
    assert len(pressures[0]) == len(pressures[2]) > 100
    difference = np.max(np.abs(pressures[2] - pressures[0])) / np.max(np.abs(pressures[0]))
    assert difference < 10 * SOLVER_ATOL

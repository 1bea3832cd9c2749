"""Checkpoint and resume: a run stopped by SIGINT/SIGTERM (or killed with SIGKILL) and
resumed ends with the same wall pressures and step sequence as an uninterrupted one, a
finished run extends to a later t_end, and a resume that does not fit is refused."""
import os
import shlex
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT, SOLVER_ATOL
from hopper_fenicsx.outputs.io import read_csv

SHORT = ["--set=time.t_end=0.08", "--set=output.times=[0.02]", "--set=output.checkpoint_every=4",
         "-q"]


def environment():
    env = dict(os.environ)
    for key in [k for k in env if k.startswith(("OMPI_COMM_WORLD", "PMIX_", "PMI_"))]:
        env.pop(key)
    return env


@pytest.fixture(scope="module")
def reference(tmp_path_factory, comm):
    if comm.size > 1:
        pytest.skip("runs its own processes")
    out = tmp_path_factory.mktemp("reference") / "run"
    subprocess.run([sys.executable, str(ROOT / "run.py"), "discharge", "-o", str(out), *SHORT],
                   check=True, cwd=ROOT, env=environment(), capture_output=True)
    return out


def pressures(directory):
    rows = sorted((r["time"], r["wall"], round(r["x"], 9), round(r["y"], 9), r["p_n"])
                  for r in read_csv(directory / "wall_pressure.csv"))
    return [r[:4] for r in rows], np.array([r[4] for r in rows])


def assert_same_run(directory, reference, anywhere=False):
    """The same wall pressures and steps. A run resumed from a checkpoint of the regular
    ones (output times, checkpoint_every) takes the uninterrupted run's path: that run also
    drops its kept Jacobian there (time_stepping.simulate), so to rounding. One `anywhere`, from a
    checkpoint a signal asked for at any step, restarts the matrix the other kept: the same
    steps and the same answer to the solver's tolerance (solver.atol of the weight: 0.42
    atol of the largest pressure apart, measured at atol 1e-5)."""
    keys, values = pressures(directory)
    reference_keys, reference_values = pressures(reference)
    assert keys == reference_keys
    tolerance = SOLVER_ATOL if anywhere else 1e-10
    assert np.max(np.abs(values - reference_values)) <= tolerance * np.max(
        np.abs(reference_values))
    steps = [(h["time"], h["iterations"]) for h in read_csv(directory / "history.csv")]
    theirs = [(h["time"], h["iterations"]) for h in read_csv(reference / "history.csv")]
    if anywhere:
        steps, theirs = [h[0] for h in steps], [h[0] for h in theirs]
    assert steps == theirs


def stop_after_first_checkpoint(out, signal_number, *extra):
    """Start the run, wait for its first checkpoint, send the signal: (status, stderr)."""
    process = subprocess.Popen([sys.executable, str(ROOT / "run.py"), "discharge", "-o",
                                str(out), *SHORT, *extra], cwd=ROOT, env=environment(),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    checkpoint = out.with_name(out.name + ".partial") / "checkpoint.h5"
    deadline = time.monotonic() + 120
    while not checkpoint.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal_number)
    _, stderr = process.communicate(timeout=120)
    return process.returncode, stderr.strip().splitlines()


def resume(out, *extra):
    return subprocess.run([sys.executable, str(ROOT / "run.py"), "discharge", "-o", str(out),
                           *SHORT, *extra, "--resume"], cwd=ROOT, env=environment(),
                          capture_output=True, text=True)


@pytest.mark.parametrize("signal_number, status", [(signal.SIGINT, 130),
                                                   (signal.SIGTERM, 143)])
def test_interrupted_run_resumes_to_the_same_result(tmp_path, reference, signal_number,
                                                    status):
    out = tmp_path / "run"
    code, err = stop_after_first_checkpoint(out, signal_number)
    assert code == status, err
    assert len(err) == 1 and err[0].startswith(f"error: {signal.Signals(signal_number).name}: "
                                               "interrupted after step ")
    assert "--resume" in err[0] and "Traceback" not in err[0]
    assert not out.exists() and (tmp_path / "run.partial" / "history.csv").exists()
    done = resume(out)
    assert done.returncode == 0, done.stderr
    assert_same_run(out, reference, anywhere=True)
    assert not (tmp_path / "run.partial").exists()


def test_killed_run_resumes_to_the_same_result(tmp_path, reference):
    out = tmp_path / "run"
    code, _ = stop_after_first_checkpoint(out, signal.SIGKILL)
    assert code == -signal.SIGKILL
    done = resume(out)
    assert done.returncode == 0, done.stderr
    assert_same_run(out, reference)


def test_finished_run_extends_to_a_later_end(tmp_path, reference):
    out = tmp_path / "run"
    first = subprocess.run([sys.executable, str(ROOT / "run.py"), "discharge", "-o", str(out),
                            *SHORT, "--set=time.t_end=0.04"], cwd=ROOT, env=environment(),
                           capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    done = resume(out)  # to SHORT's t_end = 0.08
    assert done.returncode == 0, done.stderr
    keys, values = pressures(out)
    reference_keys, reference_values = pressures(reference)
    at = {k[0] for k in keys}
    assert at == {0.0, 0.02, 0.04, 0.08}  # the first run's end is kept as an output
    same = [i for i, k in enumerate(reference_keys) if k[0] in (0.0, 0.02, 0.08)]
    mine = [i for i, k in enumerate(keys) if k[0] in (0.0, 0.02, 0.08)]
    assert [keys[i] for i in mine] == [reference_keys[i] for i in same]
    assert np.max(np.abs(values[mine] - reference_values[same])) <= \
        1e-10 * np.max(np.abs(reference_values))


@pytest.mark.parametrize("change, says", [("--set=material.E=6e7", "material.E"),
                                          ("--set=solver.degree=1", "solver.degree")])
def test_resume_of_another_scene_is_refused(tmp_path, reference, change, says):
    out = tmp_path / "run"
    code, _ = stop_after_first_checkpoint(out, signal.SIGTERM)
    assert code == 143
    done = resume(out, change)
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1 and err[0].startswith("error: --resume")
    assert says in err[0]
    assert (tmp_path / "run.partial" / "checkpoint.h5").exists()  # kept for a fitting resume


def test_resume_without_a_checkpoint_is_refused(tmp_path, comm):
    if comm.size > 1:
        pytest.skip("runs its own processes")
    done = resume(tmp_path / "nothing")
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1 and err[0].startswith("error: --resume")
    assert os.listdir(tmp_path) == []


def test_a_serial_checkpoint_resumes_on_two_ranks(tmp_path, reference, run_cli):
    """Checkpoints are keyed by coordinates, not by a partition: a serial run's end state
    goes on under mpirun -n 2 and agrees with the serial run to solver tolerance."""
    out = tmp_path / "run"
    status, _, err = run_cli("discharge", "-o", out, *SHORT, "--set=time.t_end=0.04")
    assert status == 0, err
    status, _, err = run_cli("discharge", "-o", out, *SHORT, "--resume", mpi_ranks=2)
    assert status == 0, err
    keys, values = pressures(out)
    reference_keys, reference_values = pressures(reference)
    final = [i for i, k in enumerate(keys) if k[0] == 0.08]
    final_reference = [i for i, k in enumerate(reference_keys) if k[0] == 0.08]
    assert [keys[i] for i in final] == [reference_keys[i] for i in final_reference]
    assert np.max(np.abs(values[final] - reference_values[final_reference])) < \
        1e-6 * np.max(np.abs(reference_values))


def test_ctrl_c_on_two_ranks_ends_in_one_line_and_resumes(tmp_path, reference):
    """`run.py -n 2`: mpirun given Ctrl-C itself would exit with 1 whatever the ranks do,
    so the launcher turns it into SIGUSR2, which mpirun forwards (hopper_fenicsx.cli.launcher):
    exit 130, one line, and the run continues on two ranks to the serial result."""
    out = tmp_path / "run"
    env = {**environment(), "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    command = [sys.executable, str(ROOT / "run.py"), "-n", "2", "discharge", "-o", str(out), *SHORT]
    process = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    checkpoint = out.with_name(out.name + ".partial") / "checkpoint.h5"
    deadline = time.monotonic() + 120
    while not checkpoint.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    err = stderr.strip().splitlines()
    assert process.returncode == 130, err
    assert len(err) == 1 and err[0].startswith("error: SIGINT: interrupted after step "), err
    assert err[0].endswith("continue with: " + shlex.join(["run.py", *command[2:], "--resume"]))
    done = subprocess.run([*command, "--resume"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    keys, values = pressures(out)
    reference_keys, reference_values = pressures(reference)
    assert keys == reference_keys
    # To the solver's tolerance (measured 0.39 atol of the largest pressure, atol 1e-5).
    assert np.max(np.abs(values - reference_values)) < SOLVER_ATOL * np.max(
        np.abs(reference_values))


def test_a_bdf2_run_resumes_with_both_its_levels(tmp_path, comm):
    """BDF2 steps from x^n and x^(n-1): the checkpoint keeps both (and the last dt), so a
    killed BDF2 run resumes onto the uninterrupted one's path. Restarting with one level
    (a backward Euler step) would move the next step by O(dt^2), far above 1e-10."""
    if comm.size > 1:
        pytest.skip("runs its own processes")
    bdf2 = ["--set=time.scheme=bdf2"]
    reference = tmp_path / "reference"
    subprocess.run([sys.executable, str(ROOT / "run.py"), "discharge", "-o", str(reference),
                    *SHORT, *bdf2], check=True, cwd=ROOT, env=environment(),
                   capture_output=True)
    out = tmp_path / "run"
    code, _ = stop_after_first_checkpoint(out, signal.SIGKILL, *bdf2)
    assert code == -signal.SIGKILL
    done = resume(out, *bdf2)
    assert done.returncode == 0, done.stderr
    assert_same_run(out, reference)

"""`run.py -n N`: the number of ranks is checked like any input, and mpirun's banners that
repeat the ranks' own line are dropped while everything else passes (the Ctrl-C itself:
tests/test_resume.py)."""
import io
import os
import subprocess
import sys

import pytest

from conftest import ROOT
from hopper_fenicsx.cli.launcher import relay_stderr, split_ranks


@pytest.mark.parametrize("argv, expected", [
    (["-n", "2", "discharge", "-o", "x"], (2, ["discharge", "-o", "x"])),
    (["--ranks=3", "study", "work-precision"], (3, ["study", "work-precision"])),
    (["discharge", "-n", "2"], (None, ["discharge", "-n", "2"])),  # a scene's own options
])
def test_ranks_lead_the_arguments(argv, expected):
    assert split_ranks(argv) == expected


@pytest.mark.parametrize("argv, says", [(["-n"], "needs a number"),
                                        (["-n", "two", "fill", "-o", "o"], "'two'"),
                                        (["--ranks=0", "fill", "-o", "o"], "1 or more")])
def test_a_bad_number_of_ranks_is_one_line_and_exit_2(tmp_path, argv, says):
    done = subprocess.run([sys.executable, str(ROOT / "run.py"), *argv],
                          capture_output=True, text=True, cwd=tmp_path)
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1 and says in err[0], err
    assert err[0].startswith(("error: -n", "error: --ranks"))
    assert list(tmp_path.iterdir()) == []


RULE = "-" * 74 + "\n"


def test_the_non_zero_exit_banners_are_dropped_and_the_rest_kept():
    text = ("mpirun: Forwarding signal 12 to job\n"
            "error: SIGINT: interrupted after step 5\n"
            + RULE + "Primary job  terminated normally, but 1 process returned\n"
            "a non-zero exit code. Per user-direction, the job has been aborted.\n" + RULE
            + RULE + "mpirun detected that one or more processes exited with non-zero status\n"
            + RULE
            + RULE + "There are not enough slots available in the system\n" + RULE
            + "mpirun: Forwarding signal 10 to job\n")
    out = io.StringIO()
    relay_stderr(io.StringIO(text), out)
    assert out.getvalue() == ("error: SIGINT: interrupted after step 5\n"
                              + RULE + "There are not enough slots available in the system\n"
                              + RULE + "mpirun: Forwarding signal 10 to job\n")


@pytest.mark.parametrize("argv, says", [
    (["--help"], ["run.py -n N", "run.py study NAME", "work-precision"]),
    (["-n", "2", "--help"], ["usage: run.py", "run.py -n N"]),  # help starts no ranks
    (["study", "--help"], ["work-precision", "stability", "flow-pattern"]),
    (["-n", "2", "study", "-h"], ["usage: run.py [-n N] study NAME"]),
])
def test_help_names_every_entry_point_and_starts_no_ranks(tmp_path, argv, says):
    fake = tmp_path / "bin"  # an mpirun that fails: help must not start one
    fake.mkdir()
    (fake / "mpirun").write_text("#!/bin/sh\nexit 1\n")
    (fake / "mpirun").chmod(0o755)
    env = {**os.environ, "PATH": f"{fake}:{os.environ['PATH']}"}
    work = tmp_path / "work"
    work.mkdir()
    done = subprocess.run([sys.executable, str(ROOT / "run.py"), *argv], capture_output=True,
                          text=True, cwd=work, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    for text in says:
        assert text in done.stdout
    assert list(work.iterdir()) == []

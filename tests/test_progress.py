"""The progress line: share done, steps per second, ETA and retries, live on a terminal
and every `interval` seconds in a log."""
import io

import pytest

from hopper_fenicsx.outputs.progress import Progress


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_eta_from_the_share_of_simulated_time_done():
    clock, out = Clock(), io.StringIO()
    progress = Progress("discharge", 2.0, stream=out, interval=10.0, live=False, clock=clock)
    clock.now += 12.0
    progress.update(0.5, 250, 1)  # a quarter done in 12 s: 36 s to go
    line = out.getvalue().strip()
    assert line == ("discharge:  25.0%  t = 0.5 / 2 s  step 250  20.8 steps/s  ETA 36 s  "
                    "retries 1")


def test_a_log_gets_a_line_every_interval_and_one_at_the_end():
    clock, out = Clock(), io.StringIO()
    progress = Progress("fill", 1.0, stream=out, interval=10.0, live=False, clock=clock)
    for step in range(1, 101):  # 100 steps, 0.3 s each: 30 s
        clock.now += 0.3
        progress.update(step / 100, step, 0)
    progress.close()
    lines = out.getvalue().splitlines()
    # After the first step past 10 s (34 steps, 10.2 s) and past 20.2 s (68), and the end.
    assert [line.split("step ")[1].split()[0] for line in lines] == ["34", "68", "100"]
    assert lines[-1].startswith("fill: 100.0%  t = 1 / 1 s  step 100") and "ETA 0 s" in lines[-1]
    assert "\r" not in out.getvalue()


def test_a_terminal_gets_one_live_line_and_messages_above_it():
    clock, out = Clock(), io.StringIO()
    progress = Progress("fill", 1.0, stream=out, live=True, clock=clock)
    clock.now += 60.0
    progress.update(0.1, 1, 0)  # 10% in a minute: 9 minutes to go
    progress.message("step 2 did not converge; retrying")
    clock.now += 60.0
    progress.update(0.2, 2, 1)
    progress.close()
    text = out.getvalue()
    assert text.count("\n") == 2  # the message, and the final line
    assert "ETA 9 min 00 s" in text and "ETA 8 min 00 s" in text
    shown = text.split("\r\x1b[K")
    assert shown[2] == "step 2 did not converge; retrying\n" + shown[1]  # redrawn after it
    assert shown[-1].startswith("fill:  20.0%") and shown[-1].endswith("retries 1\n")


class _Terminal:
    def isatty(self):
        return True


@pytest.mark.parametrize("environment, parent_stdout, live", [
    ({}, "pipe:[7]", True),  # not under mpirun: the stream itself decides
    ({"OMPI_COMM_WORLD_SIZE": "2"}, "/dev/pts/3", True),  # mpirun on a terminal
    ({"OMPI_COMM_WORLD_SIZE": "2"}, "pipe:[7]", False),  # mpirun ... | tee log
    ({"OMPI_COMM_WORLD_SIZE": "2"}, "/home/user/run.log", False),  # mpirun ... > run.log
])
def test_under_mpirun_the_live_line_follows_mpiruns_own_stdout(monkeypatch, environment,
                                                                parent_stdout, live):
    """Every rank's stdout is a pseudo-terminal under mpirun; a redirected mpirun gets the
    log form, not carriage returns in its file."""
    from hopper_fenicsx.outputs import progress
    for name in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE"):
        monkeypatch.delenv(name, raising=False)
    for name, value in environment.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setattr(progress.os, "readlink", lambda path: parent_stdout)
    assert progress.watched(_Terminal()) is live

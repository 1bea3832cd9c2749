"""Rank 0's view of a running scene: the share of simulated time done, steps per second, the
estimated time to the end and the retries so far.

On a terminal it is one live line, redrawn in place; in a log (stdout not a terminal) it is a
line every `interval` seconds and one at the end. Messages (a retried step) go above it.
"""
from __future__ import annotations

import os
import sys
import time


def _duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    hours, rest = divmod(seconds, 3600)
    minutes, seconds = divmod(rest, 60)
    if hours:
        return f"{hours} h {minutes:02d} min"
    return f"{minutes} min {seconds:02d} s" if minutes else f"{seconds} s"


def watched(stream) -> bool:
    """Whether a person watches `stream`: a terminal. Under mpirun every rank's stdout is a
    pseudo-terminal of mpirun's, even when mpirun's own output goes to a file or a pipe, so
    there it is mpirun's stdout that decides (its parent's, on Linux)."""
    if not stream.isatty():
        return False
    if "OMPI_COMM_WORLD_SIZE" not in os.environ and "PMI_SIZE" not in os.environ:
        return True
    try:
        target = os.readlink(f"/proc/{os.getppid()}/fd/1")
    except OSError:
        return True
    return target.startswith(("/dev/pts/", "/dev/tty"))


class Progress:
    def __init__(self, label: str, t_end: float, stream=None, interval: float = 10.0,
                 live: bool | None = None, clock=time.monotonic):
        self.label, self.t_end = label, t_end
        self.stream = stream or sys.stdout
        self.live = watched(self.stream) if live is None else live
        self.interval, self.clock = interval, clock
        self.start = self.last_print = clock()
        self.state = (0.0, 0, 0)  # (t, steps, retries)
        self.shown = False  # a live line is on screen

    def line(self) -> str:
        t, steps, retries = self.state
        elapsed = self.clock() - self.start
        done = min(1.0, t / self.t_end) if self.t_end > 0 else 1.0
        rate = steps / elapsed if elapsed > 0 else 0.0
        eta = elapsed * (1 - done) / done if done > 0 else float("nan")
        eta_text = _duration(eta) if done > 0 else "?"
        return (f"{self.label}: {100 * done:5.1f}%  t = {t:.4g} / {self.t_end:g} s  "
                f"step {steps}  {rate:.3g} steps/s  ETA {eta_text}  retries {retries}")

    def _write(self, text: str, end: str) -> None:
        self.stream.write(text + end)
        self.stream.flush()

    def update(self, t: float, steps: int, retries: int) -> None:
        self.state = (t, steps, retries)
        now = self.clock()
        if self.live:
            self._write("\r\x1b[K" + self.line(), "")
            self.shown = True
        elif now - self.last_print >= self.interval:
            self._write(self.line(), "\n")
            self.last_print = now

    def message(self, text: str) -> None:
        """A line of its own (above the live line, which is redrawn)."""
        if self.live and self.shown:
            self._write("\r\x1b[K" + text, "\n")
            self._write(self.line(), "")
        else:
            self._write(text, "\n")

    def close(self) -> None:
        """The final state: the live line ends, a log gets its last line."""
        if self.live:
            if self.shown:  # the line on screen is the last update's: end it there
                self._write("", "\n")
        else:
            self._write(self.line(), "\n")
        self.shown = False

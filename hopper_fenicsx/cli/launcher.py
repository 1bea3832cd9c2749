"""`run.py -n N ...`: run.py on N MPI ranks under mpirun, with Ctrl-C that ends as it does
in serial (one line, exit 130, resumable).

Why a launcher: given Ctrl-C, OpenMPI's mpirun (4.1) sends SIGTERM to the ranks and
exits with 1 whatever they do, and it refuses to forward SIGINT (ess_base_forward_signals
rejects it). It does forward SIGUSR2 and passes on the ranks' own exit status. So this
process puts mpirun in a session of its own (the terminal's Ctrl-C reaches only this
process), turns SIGINT and SIGTERM into SIGUSR2 for the job, which the ranks read as the
same request to stop after the step in progress (cli.main.StopOnSignals), and exits with
mpirun's status. A second Ctrl-C sends SIGTERM: mpirun's own abort.

No MPI here: this process is not one of the ranks.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys

# The signal the ranks read as the launcher's Ctrl-C (cli.main.StopOnSignals).
FORWARDED = signal.SIGUSR2
RANK_OPTIONS = ("-n", "--ranks")
LAUNCHED = "HOPPER_FENICSX_RANKS"  # set for the ranks: the run was started by `run.py -n N`


def split_ranks(argv: list[str]) -> tuple[int | None, list[str]]:
    """(N, the rest) from `-n N ...` or `--ranks N ...` leading the arguments, else
    (None, argv). Raises ValueError naming the option for a bad N."""
    if not argv or argv[0].split("=")[0] not in RANK_OPTIONS:
        return None, argv
    head, rest = argv[0], argv[1:]
    if "=" in head:
        value = head.split("=", 1)[1]
    elif rest:
        value, rest = rest[0], rest[1:]
    else:
        raise ValueError(f"{head.split('=')[0]}: needs a number of ranks")
    try:
        ranks = int(value)
    except ValueError:
        raise ValueError(f"{head.split('=')[0]}: '{value}' is not a whole number") from None
    if ranks < 1:
        raise ValueError(f"{head.split('=')[0]}: must be 1 or more, got {ranks}")
    return ranks, rest


def command(ranks: int, rest: list[str], script: str) -> list[str]:
    mpirun = shutil.which("mpirun")
    if mpirun is None:
        raise FileNotFoundError("-n: mpirun is not on PATH (Debian: openmpi-bin)")
    extra = ["--oversubscribe"] if ranks > (os.cpu_count() or 1) else []
    # The ranks share this machine, so shared memory carries their messages, and nothing
    # else is opened. Not TCP: in a fresh Debian 13 VM, OpenMPI 5's TCP transport warned at
    # start-up that it found no pairing between the VM's interfaces. Not libfabric (ofi),
    # which "^tcp" still let in: its progress engine polls with system calls, 3-5 s of
    # system time on a 0.3 s discharge (under 1 s with shared memory only), and the ranks
    # wait for it. "vader" is OpenMPI 4.1's name for the shared-memory transport; 5 (Debian
    # 13) calls it "sm" and still takes "vader".
    transport = ["--mca", "btl", "self,vader"]
    return [mpirun, "-n", str(ranks), *transport, *extra, sys.executable, script, *rest]


def _is_rule(line: str) -> bool:
    return len(line.strip()) >= 20 and set(line.strip()) == {"-"}


def relay_stderr(stream, out) -> None:
    """Copy mpirun's stderr, less what repeats the ranks' own line: its banners about a
    rank's non-zero exit (between rules of dashes; OpenMPI 4.1 prints one or two, 5 one,
    and only 4.1 has --quiet) and 4.1's note that it forwards our SIGUSR2. Every other
    block is passed on whole."""
    block = None
    forwarding = f"mpirun: Forwarding signal {int(FORWARDED)} to job"
    for line in stream:
        if block is None and line.strip() == forwarding:
            continue
        if block is None and _is_rule(line):
            block = [line]
        elif block is not None:
            block.append(line)
            if _is_rule(line):
                if "non-zero" not in "".join(block):
                    out.writelines(block)
                block = None
        else:
            out.write(line)
        out.flush()
    if block:
        out.writelines(block)
        out.flush()


def launch(ranks: int, rest: list[str], script: str) -> int:
    try:
        cmd = command(ranks, rest, script)
    except FileNotFoundError as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        return 2
    child = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                             start_new_session=True, env={**os.environ, LAUNCHED: str(ranks)})
    asked = []

    def forward(number, frame):
        asked.append(number)
        try:
            child.send_signal(FORWARDED if len(asked) == 1 else signal.SIGTERM)
        except ProcessLookupError:
            pass

    previous = {n: signal.signal(n, forward) for n in (signal.SIGINT, signal.SIGTERM)}
    try:
        relay_stderr(child.stderr, sys.stderr)
        status = child.wait()
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    return 128 - status if status < 0 else status

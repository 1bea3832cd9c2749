"""Backward Euler against BDF2 on the discharge, with window means over one and several
ringing periods (issue 27, item 2; docs/accuracy.md, "The time integrator").

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 nice -n 10 /usr/bin/python3 benchmarks/ringing_windows.py \
        [--cache /tmp/ring2] [--h 0.1] [--table-only]

Each run is the discharge to t = 0.3 s on mesh h with its wall stations written every
0.002 s (so that windows of any length ending at 0.1 or 0.3 can be averaged), for both
schemes at dt 0.002, 0.001, 0.0005 and BDF2 at 0.00025 (the reference). Runs are cached as
CACHE/SCHEME-DT/ (a run folder). The table: each run against the reference, and each
scheme's successive differences, seg / prof in the study's measures (compare_profiles).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hopper_fenicsx import load_scene, run_scene  # noqa: E402
from hopper_fenicsx.outputs.io import read_csv  # noqa: E402
from hopper_fenicsx.silo.wall_measures import compare_profiles  # noqa: E402
from hopper_fenicsx.studies.work_precision import StudySpec, window_mean  # noqa: E402

SPACING = 0.002  # s between written station samples (a multiple of every dt: no step is cut)
T_END = 0.3
PLAN = [(s, dt) for dt in (0.002, 0.001, 0.0005, 0.00025)
        for s in ("bdf2", "backward_euler") if not (s == "backward_euler" and dt < 0.0005)]
REFERENCE = ("bdf2", 0.00025)
WINDOWS = ((0.1, 0.04), (0.3, 0.04), (0.3, 0.1), (0.3, 0.2))  # (end, length), s


def execute(cache: Path, h: float, scheme: str, dt: float) -> None:
    from mpi4py import MPI
    directory = cache / f"{scheme}-{dt:g}"
    if (directory / "summary.json").exists():
        return
    times = "[" + ",".join(f"{SPACING * k:.4f}" for k in range(1, int(T_END / SPACING) + 1)) + "]"
    scene = load_scene("discharge", [
        f"geometry.mesh_size={h}", f"time.t_end={T_END}", f"output.times={times}",
        "output.xdmf=false", "output.figures=false", "output.checkpoint_every=0",
        f"time.dt={dt}", f"time.scheme={scheme}"])
    run_scene(scene, directory, MPI.COMM_SELF, quiet=True)
    print(f"ringing_windows: {scheme} dt {dt:g} done", flush=True)


def window(rows, end: float, length: float) -> dict:
    spec = StudySpec(t_end=T_END, times=(end,), window=length,
                     samples=int(round(length / SPACING)))
    return window_mean(rows, end, spec)


def difference(rows_a, rows_b, end, length) -> tuple[float, float]:
    a, b = window(rows_a, end, length), window(rows_b, end, length)
    values = [compare_profiles(a[w], b[w]) for w in b]
    return (max(v["segment_normal"] for v in values), max(v["profile"] for v in values))


def table(cache: Path) -> str:
    runs = {key: read_csv(cache / f"{key[0]}-{key[1]:g}" / "wall_pressure.csv")
            for key in PLAN if (cache / f"{key[0]}-{key[1]:g}" / "summary.json").exists()}
    lines = []
    for end, length in WINDOWS:
        lines += [f"Window of {length:g} s ending at t = {end:g} (seg / prof):", ""]
        for scheme in ("backward_euler", "bdf2"):
            steps = [dt for s, dt in PLAN if s == scheme and (s, dt) in runs]
            against = [f"dt {dt:g}: {100 * e[0]:.2f}% / {100 * e[1]:.2f}%"
                       for dt in steps if (scheme, dt) != REFERENCE
                       for e in [difference(runs[(scheme, dt)], runs[REFERENCE], end, length)]]
            successive = [f"{a:g} to {b:g}: {100 * e[0]:.2f}% / {100 * e[1]:.2f}%"
                          for a, b in zip(steps, steps[1:])
                          for e in [difference(runs[(scheme, a)], runs[(scheme, b)], end,
                                               length)]]
            lines.append(f"- {scheme}: against BDF2 at dt {REFERENCE[1]:g}: "
                         f"{'; '.join(against)}. Successive: {'; '.join(successive)}")
        lines.append("")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("/tmp/ring2"))
    parser.add_argument("--h", type=float, default=0.1)
    parser.add_argument("--table-only", action="store_true")
    args = parser.parse_args(argv)
    if not args.table_only:
        for scheme, dt in PLAN:
            execute(args.cache, args.h, scheme, dt)
    print(table(args.cache))


if __name__ == "__main__":
    main()

"""What each kind of pruning saves: a scene run as it is and with --no-prune, in turn.

    /usr/bin/python3 benchmarks/pruning.py [--repeats 3] [--only NAME,...]

Each pair runs A (pruned, the default) and B (--no-prune: every piece kept at a zero weight)
alternately, each a process of its own on one core, `--repeats` times; the table gives the
medians of the step loop's time (summary.json solve_time_s: assembly, solves, return maps;
set-up and compilation excluded) and of the whole run (runtime_s), their ratio A/B, what the
scene left out, and the largest wall-pressure difference between A and B relative to the
largest wall pressure (pruning is exact: rounding). Run it alone on the machine.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hopper_fenicsx.outputs.io import read_csv  # noqa: E402

QUIET = ["output.xdmf=false", "output.figures=false"]
OPENING = ["time.t_end=0.1", "output.times=[0.05]"]
PAIRS = {
    "elastic fill": ("fill", ["material.model=elastic"]),
    "fill (Mohr-Coulomb)": ("fill", []),
    "fill, frictionless walls": ("fill", ["boundaries.bin_wall.mu_w=0",
                                          "boundaries.hopper_wall.mu_w=0"]),
    "gate opening, inviscid": ("discharge", [*OPENING, "material.viscosity=0"]),
    "gate opening (the paper's)": ("discharge", OPENING),
}


def run(scene: str, overrides: list[str], directory: Path, prune: bool) -> dict:
    sets = [f"--set={o}" for o in (*QUIET, *overrides)]
    command = [sys.executable, str(ROOT / "run.py"), scene, "-o", str(directory), "-q", *sets]
    subprocess.run(command + ([] if prune else ["--no-prune"]), check=True, cwd=ROOT,
                   env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                        "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"})
    summary = json.loads((directory / "summary.json").read_text())
    walls = {(r["time"], r["wall"], r["x"], r["y"]): r["p_n"]
             for r in read_csv(directory / "wall_pressure.csv")}
    return {"solve": summary["solve_time_s"], "run": summary["runtime_s"], "walls": walls,
            "left_out": list(summary["left_out"])}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", default="")
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.only.split(",")] if args.only else list(PAIRS)
    print("| scene | left out | step loop A / B (s) | A/B | whole run A / B (s) | A/B "
          "| wall p_n A vs B |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="hopper-bench-") as tmp:
        for name in names:
            scene, overrides = PAIRS[name]
            a, b = [], []
            for i in range(args.repeats):
                a.append(run(scene, overrides, Path(tmp) / f"a{i}", prune=True))
                b.append(run(scene, overrides, Path(tmp) / f"b{i}", prune=False))
            solve_ratio = statistics.median(x["solve"] / y["solve"] for x, y in zip(a, b))
            run_ratio = statistics.median(x["run"] / y["run"] for x, y in zip(a, b))
            walls_a, walls_b = a[0]["walls"], b[0]["walls"]
            scale = max(abs(v) for v in walls_a.values())
            difference = max(abs(walls_a[k] - walls_b[k]) for k in walls_a) / scale
            print(f"| {name} | {', '.join(a[0]['left_out'])} | "
                  f"{statistics.median(x['solve'] for x in a):.2f} / "
                  f"{statistics.median(y['solve'] for y in b):.2f} | {solve_ratio:.2f} | "
                  f"{statistics.median(x['run'] for x in a):.1f} / "
                  f"{statistics.median(y['run'] for y in b):.1f} | {run_ratio:.2f} | "
                  f"{difference:.1e} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

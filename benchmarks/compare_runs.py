"""Are two run folders the same answer? The worst difference of every cell of their
wall_pressure.csv and reactions.csv (relative to that column's largest magnitude), and the
summary.json numbers that differ. Used for "unchanged to 1e-10" checks: run both codes
serially with OPENBLAS_NUM_THREADS=1 (MUMPS on 2 ranks is not bit-reproducible).

    /usr/bin/python3 benchmarks/compare_runs.py RUN_A RUN_B
"""
import csv
import json
import sys


def worst_difference(a: str, b: str, name: str) -> tuple[int, float]:
    with open(f"{a}/{name}", newline="") as f:
        rows_a = list(csv.DictReader(f))
    with open(f"{b}/{name}", newline="") as f:
        rows_b = list(csv.DictReader(f))
    if len(rows_a) != len(rows_b):
        raise SystemExit(f"{name}: {len(rows_a)} rows against {len(rows_b)}")
    numeric = {}
    for row in rows_a:
        for key, value in row.items():
            try:
                numeric[key] = max(numeric.get(key, 0.0), abs(float(value)))
            except ValueError:
                pass
    worst = 0.0
    for x, y in zip(rows_a, rows_b):
        for key in x:
            if key not in numeric:
                if x[key] != y[key]:
                    raise SystemExit(f"{name}: {key} {x[key]!r} against {y[key]!r}")
            elif numeric[key] > 0:
                worst = max(worst, abs(float(x[key]) - float(y[key])) / numeric[key])
    return len(rows_a), worst


def main(a: str, b: str) -> None:
    for name in ("wall_pressure.csv", "reactions.csv"):
        rows, worst = worst_difference(a, b, name)
        print(f"{name}: {rows} rows, worst difference / the column's largest: {worst:.3g}")
    with open(f"{a}/summary.json") as f:
        summary_a = json.load(f)
    with open(f"{b}/summary.json") as f:
        summary_b = json.load(f)
    differ = [k for k, v in summary_a.items()
              if isinstance(v, (int, float)) and summary_b.get(k) != v]
    print("summary.json numbers that differ:", ", ".join(differ) or "none")


if __name__ == "__main__":
    main(*sys.argv[1:3])

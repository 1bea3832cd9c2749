"""The work-precision frontier before and after: for each run on a study's two lines, its
estimated total error (its own family's error plus the base run's in the other knob,
precision_report.estimated_totals) against its wall time, and the frontier (the runs that
no cheaper run beats), for an old study's study.csv and a new one's.

    /usr/bin/python3 benchmarks/frontier.py OLD/study.csv NEW/study.csv -o docs/figures/frontier.png

The old study measured backward Euler's dt line against its own finest step; the new one
measures both dt lines against BDF2's finest, and also states the errors without the
bin-hopper transition's segments (`*_away`). The figure draws, per measure: the old
statement, the same backward Euler runs as the new study measures them, the new study's
whole grid (BDF2 included), and the new grid away from the transition. Prints the frontiers.
"""
from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path


def rows_of(path: Path) -> list[dict]:
    def number(value):
        try:
            return float(value)
        except ValueError:
            return value
    with open(path, newline="") as f:
        return [{k: number(v) for k, v in r.items()} for r in csv.DictReader(f)]


def totals(rows: list[dict], measure: str, families=("h", "P1", "dt", "bdf2")) -> list[tuple]:
    """(wall s, estimated total, label) per run on the two lines, references left out."""
    from hopper_fenicsx.studies.precision_report import estimated_totals
    # A family's reference is measured against itself: its own error is not known.
    picked = [r for r in estimated_totals(rows) if r["family"] in families
              and not int(r["reference"])]
    out = []
    for r in picked:
        value = r.get(f"total_{measure}", math.nan)
        if isinstance(value, float) and math.isfinite(value):
            scheme = " BDF2" if r["family"] == "bdf2" else ""
            label = f"h {r['mesh_size']:g} P{int(r['degree'])} dt {r['dt']:g}{scheme}"
            out.append((float(r["wall_s"]), value, label))
    return sorted(out)


def frontier(points: list[tuple]) -> list[tuple]:
    """The points that no cheaper point beats."""
    out, best = [], math.inf
    for point in sorted(points):
        if point[1] < best:
            out.append(point)
            best = point[1]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("-o", "--output", type=Path, required=True)
    args = parser.parse_args()
    old, new = rows_of(args.old), rows_of(args.new)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for ax, (measure, label) in zip(axes, (("segment_normal", "wall-segment normal force"),
                                           ("profile", "wall-pressure profile"))):
        curves = (
            ("before: the old study's statement", totals(old, measure, ("h", "P1", "dt")),
             "tab:gray", "o"),
            ("backward Euler runs, measured as now", totals(new, measure, ("h", "P1", "dt")),
             "tab:orange", "s"),
            ("now, BDF2 runs added", totals(new, measure), "tab:purple", "P"),
            ("now, without the transition's segments", totals(new, f"{measure}_away"),
             "tab:green", "D"))
        print(f"== {label}")
        for name, points, colour, marker in curves:
            front = frontier(points)
            ax.loglog([p[0] for p in points], [100 * p[1] for p in points], marker,
                      color=colour, alpha=0.35, ms=5)
            ax.loglog([p[0] for p in front], [100 * p[1] for p in front], "-" + marker,
                      color=colour, label=name, lw=1.4)
            print(f"  {name}: " + "; ".join(f"{p[2]} {p[0]:.0f} s {100 * p[1]:.2g}%"
                                            for p in front))
        for level in (5, 2, 1):
            ax.axhline(level, color="k", lw=0.5, ls=":")
        ax.set_xlabel("wall time of the run (s, 2 ranks)")
        ax.set_ylabel(f"estimated total error, {label} (%)")
        ax.set_title(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Work against precision: the frontier before and after (discharge to 0.3 s)")
    fig.tight_layout()
    fig.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()

"""The time integrators' observed order on the discharge (issue 27, item 2): the study's
window (StudySpec: to t = 0.3, window means before 0.05, 0.1, 0.3) for each scheme at a
family of steps on one mesh, each measured against that scheme's finest step and against
the other scheme's finest, in the study's measures.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 nice -n 10 /usr/bin/python3 benchmarks/time_order.py \
        [--cache /tmp/time_order] [--h 0.05] [--refinement 1.0] [--dts 0.004,0.002,...] \
        [--schemes backward_euler,bdf2] [--table-only] [--figure PNG]

Runs are cached under CACHE/runs/SCHEME-hH-rR-dtDT/ (wall_pressure.csv, history.csv,
meta.json), so the table rebuilds without running again.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from error_budget import SPEC, measure, pct  # noqa: E402

from hopper_fenicsx import load_scene, run_scene  # noqa: E402
from hopper_fenicsx.outputs.io import read_csv  # noqa: E402
from hopper_fenicsx.studies.work_precision import discharged_mass, window_mean  # noqa: E402


def folder(cache: Path, scheme: str, h: float, refinement: float, dt: float) -> Path:
    return cache / "runs" / f"{scheme}-h{h:g}-r{refinement:g}-dt{dt:g}"


def execute(cache, scheme, h, refinement, dt) -> None:
    from mpi4py import MPI
    directory = folder(cache, scheme, h, refinement, dt)
    if (directory / "meta.json").exists():
        return
    times = "output.times=[" + ", ".join(f"{t:.12g}" for t in SPEC.sample_times()) + "]"
    scene = load_scene("discharge", [
        f"time.t_end={SPEC.t_end}", times, f"geometry.mesh_size={h}",
        f"geometry.outlet_refinement={refinement}", f"time.dt={dt}",
        f"time.scheme={scheme}", "output.xdmf=false", "output.figures=false",
        "output.checkpoint_every=0"])
    start = time.perf_counter()
    result = run_scene(scene, directory, MPI.COMM_SELF, quiet=True)
    meta = {"scheme": scheme, "h": h, "refinement": refinement, "dt": dt,
            "wall_s": time.perf_counter() - start, "dofs": int(result.summary["dofs"]),
            "steps": int(result.summary["steps"]),
            "iterations": int(result.summary.get("iterations", 0))}
    (directory / "meta.json").write_text(json.dumps(meta))
    print(f"time_order: {scheme} h={h:g} r={refinement:g} dt={dt:g}: "
          f"{meta['wall_s']:.0f} s, {meta['steps']} steps", flush=True)


def load(cache, scheme, h, refinement, dt):
    directory = folder(cache, scheme, h, refinement, dt)
    if not (directory / "meta.json").exists():
        return None
    rows = read_csv(directory / "wall_pressure.csv")
    return {"profiles": {t: window_mean(rows, t, SPEC) for t in SPEC.times},
            "discharged": discharged_mass(read_csv(directory / "history.csv")),
            "meta": json.loads((directory / "meta.json").read_text())}


def slope(dts, errors) -> float:
    pairs = [(d, e) for d, e in zip(dts, errors) if e > 0]
    if len(pairs) < 2:
        return math.nan
    x, y = np.log([p[0] for p in pairs]), np.log([p[1] for p in pairs])
    return float(np.polyfit(x, y, 1)[0])


def table(cache, schemes, h, refinement, dts) -> str:
    runs = {(s, dt): load(cache, s, h, refinement, dt) for s in schemes for dt in dts}
    finest = min(dts)
    lines = [f"Mesh h = {h:g}, outlet_refinement {refinement:g}; errors against each "
             f"scheme's own dt = {finest:g} run and against BDF2's (seg / prof / discharged).",
             "",
             "| scheme | dt | steps | iterations | wall s | vs own finest | vs bdf2 finest |",
             "|---|---|---|---|---|---|---|"]
    reference_bdf2 = runs.get(("bdf2", finest))
    orders = {}
    for scheme in schemes:
        own = runs.get((scheme, finest))
        seg_own, seg_bdf = [], []
        for dt in dts:
            run = runs.get((scheme, dt))
            if run is None:
                continue
            m = run["meta"]
            cells = []
            for ref, store in ((own, seg_own), (reference_bdf2, seg_bdf)):
                if ref is None or ref is run:
                    cells.append("-")
                    continue
                e = measure(run, ref)
                store.append((dt, e["seg"], e["prof"]))
                cells.append(f"{pct(e['seg'])} / {pct(e['prof'])} / {pct(e['discharge'])}")
            lines.append(f"| {scheme} | {dt:g} | {m['steps']} | {m.get('iterations', '')} | "
                         f"{m['wall_s']:.0f} | {cells[0]} | {cells[1]} |")
        for label, store in (("own", seg_own), ("bdf2", seg_bdf)):
            if len(store) >= 2:
                d = [x[0] for x in store]
                orders[(scheme, label)] = (slope(d, [x[1] for x in store]),
                                           slope(d, [x[2] for x in store]))
    lines += ["", "Observed orders (log-log slope of the error against dt, seg / prof):", ""]
    for (scheme, label), (a, b) in orders.items():
        lines.append(f"- {scheme} against {label} finest: {a:.2f} / {b:.2f}")
    # Successive differences: |q(dt) - q(dt/2)| shrinks by 2^p.
    lines += ["", "Successive differences q(dt) - q(dt/2) (seg / prof) and their ratios:", ""]
    for scheme in schemes:
        present = [dt for dt in sorted(dts, reverse=True) if runs.get((scheme, dt))]
        diffs = []
        for a, b in zip(present, present[1:]):
            e = measure(runs[(scheme, a)], runs[(scheme, b)])
            diffs.append((a, e["seg"], e["prof"]))
        text = ", ".join(f"dt {a:g}: {pct(s)} / {pct(p)}" for a, s, p in diffs)
        ratios = ", ".join(f"{diffs[i][1] / diffs[i + 1][1]:.2f} / "
                           f"{diffs[i][2] / diffs[i + 1][2]:.2f}"
                           for i in range(len(diffs) - 1) if diffs[i + 1][1] > 0)
        lines.append(f"- {scheme}: {text}; ratios {ratios}")
    return "\n".join(lines)


def plot_ringing(cache, schemes, h, refinement, dts, path: Path) -> None:
    """Kinetic energy and discharge rate against time, every run of the family: the gate's
    elastic ringing, which backward Euler damps and BDF2 keeps."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for scheme in schemes:
        for dt in dts:
            directory = folder(cache, scheme, h, refinement, dt)
            if not (directory / "history.csv").exists():
                continue
            rows = [r for r in read_csv(directory / "history.csv") if int(r["converged"]) == 1]
            t = [r["time"] for r in rows]
            style = "-" if scheme == "bdf2" else "--"
            label = f"{scheme.replace('_', ' ')}, dt {dt:g}"
            axes[0].plot(t, [r["kinetic_energy"] for r in rows], style, label=label, lw=1.2)
            axes[1].plot(t, [r["discharge_rate"] for r in rows], style, label=label, lw=1.2)
    axes[0].set_ylabel("kinetic energy (J/m)")
    axes[1].set_ylabel("discharge rate (kg/s/m)")
    axes[1].set_xlabel("time after the gate opens (s)")
    axes[0].legend(fontsize=8, ncol=2)
    axes[0].set_title(f"the discharge's first {SPEC.t_end:g} s, mesh {h:g}: "
                      "backward Euler (dashed) against BDF2 (solid)", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("/tmp/time_order"))
    parser.add_argument("--h", type=float, default=0.05)
    parser.add_argument("--refinement", type=float, default=1.0)
    parser.add_argument("--dts", default="0.004,0.002,0.001,0.0005,0.00025")
    parser.add_argument("--schemes", default="backward_euler,bdf2")
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("--figure", type=Path, help="write the kinetic-energy figure here")
    args = parser.parse_args(argv)
    dts = [float(x) for x in args.dts.split(",")]
    schemes = args.schemes.split(",")
    if not args.table_only:
        for dt in sorted(dts, reverse=True):
            for scheme in schemes:
                execute(args.cache, scheme, args.h, args.refinement, dt)
    text = table(args.cache, schemes, args.h, args.refinement, dts)
    (args.cache / f"table-h{args.h:g}-r{args.refinement:g}.md").write_text(text + "\n")
    print(text)
    if args.figure:
        plot_ringing(args.cache, schemes, args.h, args.refinement, dts, args.figure)


if __name__ == "__main__":
    main()

"""The discharge rate against the outlet's width: Beverloo's law with mu(I) and the Newtonian law.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 nice /usr/bin/python3 benchmarks/beverloo.py \\
        [--cache /tmp/beverloo] [--jobs 2] [--figure docs/figures/beverloo.png]

Beverloo: W = C rho sqrt(g) B^1.5 through a slot (kg/s per metre), W = C rho sqrt(g) D^2.5
through a round outlet, for outlets many grains wide (the k d correction is below 1% here:
d = 0.53 mm). The runs are the paper's discharge scene (`run.py discharge`) with the mu(I)
law at viscosity 0 (its floor rho d sqrt(g d)) or with the paper's Newtonian 1000 Pa s,
plane (`full`) and round (`axisymmetric`), over outlets B = 0.1, 0.14, 0.2 and 0.28 m, and
mu(I) at half the fill height. The mesh is 0.05 m and refined to B / 8 at the outlet
(geometry.outlet_refinement = B / 0.4), so every outlet is resolved alike; one more mu(I) run
at B = 0.2 refines to B / 16 (the rate's mesh error). Each run goes to T_END, and its rate is
the mean of history.csv's discharge_rate over the window [T_START, T_END] (0.6-1 s; 1.5-2 s
for round mu(I), which settles more slowly); the drift is the relative difference of that window's two halves (a
settled flow has none).

Runs are cached under CACHE/runs/ (a finished one is not repeated); prints the table, the
fitted exponents and C.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RHO, G = 1600.0, 9.81
# The window of the settled rate: the plane flow settles by about 0.6 s and the Newtonian
# 1000 Pa s one by 0.1 s; the round mu(I) flow still gains 1.3% per 0.1 s at 1 s (an
# approach time of about 0.4 s), so it runs to 2 s.
SHORT, LONG = (0.6, 1.0), (1.5, 2.0)


def window(run: dict) -> tuple[float, float]:
    return LONG if (run["model"], run["law"]) == ("axisymmetric", "mu_i") else SHORT
OUTLETS = (0.1, 0.14, 0.2, 0.28)
MESH = 0.05
EXPONENT = {"full": 1.5, "axisymmetric": 2.5}
LAWS = {"mu_i": ["material.viscous=mu_i", "material.viscosity=0"],
        "newtonian": []}  # the paper's 1000 Pa s


def plan() -> list[dict]:
    runs = []
    for model in EXPONENT:
        for law in LAWS:
            for b in OUTLETS:
                runs.append(dict(model=model, law=law, outlet=b, fill=2.0, resolution=8))
        runs.append(dict(model=model, law="mu_i", outlet=0.2, fill=1.0, resolution=8))
        runs.append(dict(model=model, law="mu_i", outlet=0.2, fill=2.0, resolution=16))
    return runs


def name(run: dict) -> str:
    tail = "" if window(run) == SHORT else f"-t{window(run)[1]:g}"
    return (f"{run['model']}-{run['law']}-B{run['outlet']:g}-fill{run['fill']:g}"
            f"-res{run['resolution']}{tail}")


def overrides(run: dict) -> list[str]:
    refinement = min(1.0, run["outlet"] / run["resolution"] / MESH)
    return [*LAWS[run["law"]], f"geometry.model={run['model']}",
            f"geometry.outlet_width={run['outlet']}", f"geometry.fill_height={run['fill']}",
            f"geometry.mesh_size={MESH}", f"geometry.outlet_refinement={refinement:.6g}",
            f"time.t_end={window(run)[1]}", f"output.times=[{window(run)[1]}]",
            "output.xdmf=false",
            "output.figures=false"]


def execute(cache: Path, run: dict, skip_running: bool = False) -> Path | None:
    out = cache / "runs" / name(run)
    if (out / "summary.json").exists():
        return out
    partial = out.with_name(out.name + ".partial")
    if skip_running and partial.exists() and time.time() - partial.stat().st_mtime < 600:
        return None  # another job of this study is running it
    out.parent.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, str(ROOT / "run.py"), "discharge", "-o", str(out), "-q"]
    for item in overrides(run):
        command += ["--set", item]
    start = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{name(run)}: exit {done.returncode}: {done.stderr.strip()[-400:]}")
    (out / "wall_s.txt").write_text(f"{time.perf_counter() - start:.1f}\n")
    return out


def measure(out: Path, run: dict) -> dict:
    with open(out / "history.csv", newline="") as f:
        rows = [(float(r["time"]), float(r["dt"]), float(r["discharge_rate"]))
                for r in csv.DictReader(f) if r["discharge_rate"] not in ("", "nan")]
    t, dt, rate = map(np.array, zip(*rows))

    def mean(a, b):  # time-weighted over (a, b]
        mask = (t > a + 1e-9) & (t <= b + 1e-9)
        return float(np.sum(rate[mask] * dt[mask]) / np.sum(dt[mask]))

    start, end = window(run)
    middle = 0.5 * (start + end)
    summary = json.loads((out / "summary.json").read_text())
    return {"rate": mean(start, end), "drift": mean(middle, end) / mean(start, middle) - 1,
            "steps": summary["steps"], "retries": summary["retries"], "dofs": summary["dofs"],
            "wall_s": float((out / "wall_s.txt").read_text()) if (out / "wall_s.txt").exists()
            else summary["runtime_s"]}


def fit(outlets, rates) -> tuple[float, float]:
    """log W = log A + n log B by least squares: (n, its standard error)."""
    x, y = np.log(outlets), np.log(rates)
    design = np.vstack([x, np.ones_like(x)]).T
    coefficients, residual, *_ = np.linalg.lstsq(design, y, rcond=None)
    dof = max(len(x) - 2, 1)
    sigma2 = float(residual[0]) / dof if len(residual) else 0.0
    covariance = sigma2 * np.linalg.inv(design.T @ design)
    return float(coefficients[0]), math.sqrt(covariance[0, 0])


def beverloo_c(model: str, outlet: float, rate: float) -> float:
    return rate / (RHO * math.sqrt(G) * outlet ** EXPONENT[model])


def figure(results: list[tuple[dict, dict]], path: Path) -> None:
    import matplotlib
    import matplotlib.ticker
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, model in zip(axes, EXPONENT):
        for law, style in (("mu_i", "C0o-"), ("newtonian", "C3s--")):
            points = sorted((r["outlet"], m["rate"]) for r, m in results
                            if r["model"] == model and r["law"] == law and r["fill"] == 2.0
                            and r["resolution"] == 8)
            b, w = map(np.array, zip(*points))
            n, _ = fit(b, w)
            label = "mu(I)" if law == "mu_i" else "Newtonian 1000 Pa s"
            ax.loglog(b, w, style, label=f"{label}: exponent {n:.2f}")
        b = np.array(OUTLETS)
        anchor = [m["rate"] for r, m in results if r["model"] == model and r["law"] == "mu_i"
                  and r["outlet"] == 0.2 and r["fill"] == 2.0 and r["resolution"] == 8][0]
        ax.loglog(b, anchor * (b / 0.2) ** EXPONENT[model], "k:",
                  label=f"Beverloo's slope {EXPONENT[model]:g}")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xticks(OUTLETS, [f"{b:g}" for b in OUTLETS])
        ax.set_xlabel("outlet B (m)" if model == "full" else "outlet diameter D (m)")
        ax.set_ylabel("settled rate (kg/s per m)" if model == "full" else "settled rate (kg/s)")
        ax.set_title("plane slot" if model == "full" else "round outlet")
        ax.legend(fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Settled discharge rate (mean over t = 0.6-1 s; round mu(I): 1.5-2 s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("/tmp/beverloo"))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--figure", type=Path)
    parser.add_argument("--models", default=",".join(EXPONENT),
                        help="run only these models' runs (the table needs them all)")
    parser.add_argument("--reverse", action="store_true",
                        help="last run first (a second job on the same cache)")
    args = parser.parse_args()
    runs = plan()
    todo = [r for r in runs if r["model"] in args.models.split(",")]
    if args.reverse:
        todo.reverse()
    with ThreadPoolExecutor(args.jobs) as pool:
        list(pool.map(lambda r: execute(args.cache, r, skip_running=True), todo))
    if len(todo) < len(runs):
        return
    outs = [execute(args.cache, r) for r in runs]
    results = [(r, measure(o, r)) for r, o in zip(runs, outs)]
    print("| model | law | B | fill | outlet h | dofs | steps (retries) | rate | drift | C | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r, m in results:
        print(f"| {r['model']} | {r['law']} | {r['outlet']:g} | {r['fill']:g} | B/{r['resolution']} "
              f"| {m['dofs']} | {m['steps']} ({m['retries']}) | {m['rate']:.4g} | "
              f"{m['drift']:+.1%} | {beverloo_c(r['model'], r['outlet'], m['rate']):.3f} | "
              f"{m['wall_s']:.0f} |")
    for model in EXPONENT:
        for law in LAWS:
            points = [(r["outlet"], m["rate"]) for r, m in results if r["model"] == model
                      and r["law"] == law and r["fill"] == 2.0 and r["resolution"] == 8]
            n, se = fit(*map(np.array, zip(*points)))
            print(f"{model} {law}: exponent {n:.3f} +- {se:.3f} (Beverloo {EXPONENT[model]:g})")
        rate = {(r["fill"], r["resolution"]): m["rate"] for r, m in results
                if r["model"] == model and r["law"] == "mu_i" and r["outlet"] == 0.2}
        print(f"{model} mu_i at B = 0.2: fill 1 -> 2 changes the rate by "
              f"{rate[2.0, 8] / rate[1.0, 8] - 1:+.2%}; outlet h B/8 -> B/16 by "
              f"{rate[2.0, 16] / rate[2.0, 8] - 1:+.2%}")
    if args.figure:
        figure(results, args.figure)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()

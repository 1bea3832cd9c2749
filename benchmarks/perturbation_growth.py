"""Growth of a tolerance-level perturbation in the default discharge (issue 27, item 3).

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 nice -n 10 /usr/bin/python3 \
        benchmarks/perturbation_growth.py [--cache /tmp/perturbation_growth] [--jobs 2] \
        [--cases H@VISC@TEND,...] [--tight H@VISC@TEND,...] [--sizes H@VISC@TEND,...] \
        [--table-only] [--curves]

docs/perturbation-growth.md's runs: the default, then
    ... perturbation_growth.py --sizes 0.025@1000@0.04,0.035@1000@0.2 --curves

Each case (mesh size h, material.viscosity, t_end) runs the built-in `discharge` scene (it
starts from the in-memory fill) twice, serially (MPI.COMM_SELF), on the same time grid
(dt = 0.002, no step halved in either run: checked from the step counts):

    base    the scene as it is (solver.atol = 1e-5, solver.rtol = 1e-8)
    tight      the nonlinear tolerance ten times tighter (solver.atol = 1e-6, rtol = 1e-9)
    perturbed  the initial state (the fill's end stress) perturbed by a relative 1e-8

The preceding fill keeps its own solver (run/drive.preceding_scene), so both runs start
from the same fill state; the second run's every step differs from the first's by about
the first's convergence error: a perturbation of the solver tolerance's size, fed in at
every step. `perturbed` keeps the solver and perturbs the start once. Wall pressures
(p_n_facet) are written every 0.02 s. The measure is

    d(t) = max over the walls' facets |p_other - p_base| / max over the facets |p_base|

at each output time, and the e-folding rate is the log-linear least-squares slope of d(t)
over the interval where it grows: from the first time d exceeds 3x its floor (the median
of d over 0 < t <= 0.2 s) up to the last time before d first exceeds 5e-2 (saturation: the
note's 12% at 2 s), the longest such stretch with at least 5 points over which d grows at
least tenfold ("no growth" otherwise). The same fit on d's running maximum (its envelope,
less spiky) is the second rate. `perturbed` (the measure in docs/perturbation-growth.md):
the fill's end stress (stress_n) times (1 + 1e-8 N(0, 1)), a seeded random field, by a
monkeypatch of run.drive.run_preceding (the package is not edited); --sizes runs the same
with 1e-10 and 1e-6 over a short window, to see whether the early difference scales with
the perturbation or jumps to the solver tolerance's level. Runs go to
CACHE/runs/h<h>-mu<visc>-<variant>/ (wall_pressure.csv, history.csv, meta.json) and are
skipped when there (or running: .partial); --jobs runs them as parallel processes (one
core each).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hopper_fenicsx import load_scene, run_scene  # noqa: E402
from hopper_fenicsx.outputs.io import read_csv  # noqa: E402

# (h, viscosity, t_end); each runs `base` and `perturbed` (and `tight` where --tight names it).
CASES = [(0.025, 1000.0, 0.8), (0.035, 1000.0, 1.0), (0.05, 1000.0, 1.0),
         (0.05, 300.0, 1.0), (0.05, 3000.0, 1.0), (0.035, 300.0, 1.0),
         (0.035, 3000.0, 1.0)]
TIGHT = [(0.025, 1000.0, 0.8)]
# --sizes: short runs with initial perturbations of other sizes (is the early difference
# proportional to the perturbation, or the solver tolerance's whatever its size?)
SIZES = ("perturbed1e-10", "perturbed1e-6")
VARIANTS = {"base": [], "tight": ["solver.atol=1e-6", "solver.rtol=1e-9"], "perturbed": []}
PERTURBATION = 1e-8  # "perturbed": the fill's end stress times (1 + PERTURBATION * N(0, 1))
SEED = 27
OUTPUT_DT = 0.02
FLOOR_T = 0.2        # the floor: median of d over t <= FLOOR_T
ABOVE_FLOOR = 3.0    # the fit starts where d > ABOVE_FLOOR * floor
SATURATION = 5e-2    # ... and ends before d first exceeds this
MIN_POINTS = 5
MIN_GAIN = 10.0


def folder(cache: Path, h: float, visc: float, variant: str) -> Path:
    return cache / "runs" / f"h{h:g}-mu{visc:g}-{variant}"


def overrides(h: float, visc: float, t_end: float, variant: str) -> list[str]:
    n = int(round(t_end / OUTPUT_DT))
    times = "output.times=[" + ", ".join(f"{OUTPUT_DT * k:.12g}" for k in range(1, n + 1)) + "]"
    return [f"geometry.mesh_size={h}", f"material.viscosity={visc}", f"time.t_end={t_end}",
            times, "output.xdmf=false", "output.figures=false",
            "output.checkpoint_every=0"] + VARIANTS.get(variant, [])


def execute(cache: Path, h: float, visc: float, t_end: float, variant: str) -> None:
    from mpi4py import MPI
    directory = folder(cache, h, visc, variant)
    if (directory / "meta.json").exists():
        return
    scene = load_scene("discharge", overrides(h, visc, t_end, variant))
    start = time.perf_counter()
    if variant.startswith("perturbed"):
        size = float(variant[len("perturbed"):] or PERTURBATION)
        from hopper_fenicsx.run import drive
        original = drive.run_preceding

        def perturbed_preceding(*args, **kwargs):
            first = original(*args, **kwargs)
            values = first.stress_n.x.array
            noise = np.random.default_rng(SEED).standard_normal(values.shape)
            values[:] = values * (1.0 + size * noise)
            return first

        drive.run_preceding = perturbed_preceding
        try:
            result = run_scene(scene, directory, MPI.COMM_SELF, quiet=True)
        finally:
            drive.run_preceding = original
    else:
        result = run_scene(scene, directory, MPI.COMM_SELF, quiet=True)
    wall_s = time.perf_counter() - start
    summary = result.summary
    meta = {"h": h, "viscosity": visc, "t_end": t_end, "variant": variant, "wall_s": wall_s,
            "dofs": int(summary["dofs"]), "steps": int(summary["steps"])}
    (directory / "meta.json").write_text(json.dumps(meta))
    print(f"perturbation_growth: h={h:g} mu={visc:g} {variant}: {wall_s:.0f} s, "
          f"{meta['steps']} steps", flush=True)


def run_all(cache: Path, cases, tight, jobs: int, wait_pids=(), sizes=()) -> None:
    """Every missing run, `jobs` child processes at a time (one serial run each); processes
    `wait_pids` (runs started before) count against `jobs` while they live."""
    plan = ([(c, v) for c in cases for v in ("base", "perturbed")] + [(c, "tight") for c in tight]
            + [(c, v) for c in sizes for v in ("base",) + SIZES])
    queue = [(c, v) for c, v in plan
             if not (folder(cache, c[0], c[1], v) / "meta.json").exists()
             and not Path(str(folder(cache, c[0], c[1], v)) + ".partial").exists()]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               PYTHONPATH=str(ROOT))
    running: list[subprocess.Popen] = []
    while queue or running:
        others = sum(1 for pid in wait_pids if Path(f"/proc/{pid}").exists()
                     and "zombie" not in Path(f"/proc/{pid}/status").read_text().lower())
        while queue and len(running) + others < jobs:
            (h, visc, t_end), variant = queue.pop(0)
            cmd = [sys.executable, __file__, "--cache", str(cache), "--one",
                   f"{h:g}@{visc:g}@{t_end:g}@{variant}"]
            running.append(subprocess.Popen(cmd, env=env))
        time.sleep(2.0)
        for p in list(running):
            if p.poll() is not None:
                running.remove(p)
                if p.returncode:
                    print(f"perturbation_growth: {' '.join(p.args[-1:])} failed "
                          f"({p.returncode})", flush=True)


# ----------------------------------------------------------------------------- measures
def pressures(directory: Path) -> dict[float, np.ndarray]:
    rows = read_csv(directory / "wall_pressure.csv")
    out: dict[float, list] = {}
    for r in rows:
        out.setdefault(round(float(r["time"]), 9), []).append(
            (str(r["wall"]), float(r["s"]), float(r["p_n_facet"])))
    return {t: np.array([p for _, _, p in sorted(v)]) for t, v in out.items()}


def difference(cache: Path, h: float, visc: float, variant: str
               ) -> tuple[np.ndarray, np.ndarray, dict]:
    a_dir, b_dir = folder(cache, h, visc, "base"), folder(cache, h, visc, variant)
    a, b = pressures(a_dir), pressures(b_dir)
    times = sorted(set(a) & set(b))
    d = np.array([float(np.max(np.abs(b[t] - a[t])) / max(float(np.max(np.abs(a[t]))), 1e-300))
                  for t in times])
    ma = json.loads((a_dir / "meta.json").read_text())
    mb = json.loads((b_dir / "meta.json").read_text())
    return np.array(times), d, {"base": ma, "other": mb}


def fit(t: np.ndarray, d: np.ndarray) -> dict:
    floor = float(np.median(d[(t > 0) & (t <= FLOOR_T + 1e-12)]))
    over = np.nonzero(d > SATURATION)[0]
    stop = int(over[0]) if over.size else len(d)
    ok = (d > ABOVE_FLOOR * floor)
    ok[stop:] = False
    best = (0, 0)  # longest contiguous stretch of ok
    i = 0
    while i < len(ok):
        if ok[i]:
            j = i
            while j + 1 < len(ok) and ok[j + 1]:
                j += 1
            if j - i > best[1] - best[0]:
                best = (i, j + 1)
            i = j + 1
        else:
            i += 1
    out = {"floor": floor, "d_max": float(np.max(d)), "t_dmax": float(t[int(np.argmax(d))]),
           "d_end": float(d[-1]), "rate": None, "env_rate": None}
    # The same fit on the running maximum of d (its envelope: monotone, less spiky), from
    # where it first exceeds ABOVE_FLOOR * floor to where it first exceeds SATURATION.
    env = np.maximum.accumulate(d)
    i0 = np.nonzero((env > ABOVE_FLOOR * floor) & (t > FLOOR_T))[0]
    i1 = np.nonzero(env > SATURATION)[0]
    if i0.size:
        a, b = int(i0[0]), (int(i1[0]) + 1 if i1.size else len(d))
        if b - a >= MIN_POINTS and env[b - 1] >= MIN_GAIN * env[a]:
            out.update(env_rate=float(np.polyfit(t[a:b], np.log(env[a:b]), 1)[0]),
                       env_t0=float(t[a]), env_t1=float(t[b - 1]))
    # growth: at least MIN_POINTS points and d at least MIN_GAIN-fold larger at the end
    if best[1] - best[0] >= MIN_POINTS and d[best[1] - 1] >= MIN_GAIN * d[best[0]]:
        tt, ld = t[best[0]:best[1]], np.log(d[best[0]:best[1]])
        slope, icpt = np.polyfit(tt, ld, 1)
        resid = ld - (slope * tt + icpt)
        out.update(rate=float(slope), t0=float(tt[0]), t1=float(tt[-1]), points=len(tt),
                   d0=float(d[best[0]]), d1=float(d[best[1] - 1]),
                   rms_log=float(np.sqrt(np.mean(resid ** 2))))
    return out


def table(cache: Path, cases, tight, curves: bool, sizes=()) -> None:
    print("| h | viscosity (Pa s) | perturbation | t_end (s) | steps base/other | floor | "
          "rate (1/s) | e-folding time (s) | fit interval (s) | d at fit ends | "
          "envelope rate (1/s), interval | largest d (at t) | wall s base/other |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = []
    for (h, visc, t_end), variant in ([(c, "perturbed") for c in cases]
                                      + [(c, "tight") for c in tight]
                                      + [(c, v) for c in sizes for v in SIZES]):
        try:
            t, d, meta = difference(cache, h, visc, variant)
        except FileNotFoundError:
            print(f"| {h:g} | {visc:g} | {variant} | {t_end:g} | not run | | | | | | | |")
            continue
        f = fit(t, d)
        steps = f"{meta['base']['steps']}/{meta['other']['steps']}"
        walls = f"{meta['base']['wall_s']:.0f}/{meta['other']['wall_s']:.0f}"
        if f["rate"] is None:
            rate = efold = interval = ends = "no growth"
        else:
            rate = f"{f['rate']:.1f}"
            efold = f"{1.0 / f['rate']:.3f}" if f["rate"] > 0 else "-"
            interval = f"{f['t0']:.2f}-{f['t1']:.2f} ({f['points']} pts)"
            ends = f"{f['d0']:.1e} - {f['d1']:.1e}"
        env = ("-" if f["env_rate"] is None else
               f"{f['env_rate']:.1f}, {f['env_t0']:.2f}-{f['env_t1']:.2f}")
        print(f"| {h:g} | {visc:g} | {variant} | {t_end:g} | {steps} | {f['floor']:.1e} | {rate} "
              f"| {efold} | {interval} | {ends} | {env} | {f['d_max']:.2e} ({f['t_dmax']:.2f}) "
              f"| {walls} |")
        lines.append((h, visc, variant, t, d))
    if curves:
        for h, visc, variant, t, d in lines:
            print(f"\nd(t), h={h:g}, viscosity={visc:g}, {variant}:")
            print("  " + "  ".join(f"{ti:.2f}:{di:.1e}" for ti, di in zip(t, d)))


def parse_cases(text: str):
    out = []
    for item in text.split(","):
        h, visc, t_end = (float(x) for x in item.split("@"))
        out.append((h, visc, t_end))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/perturbation_growth"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cases", type=parse_cases, default=CASES,
                    help="H@VISCOSITY@TEND,... (default: %(default)s)")
    ap.add_argument("--tight", type=parse_cases, default=TIGHT,
                    help="cases that also run `tight` (default: %(default)s)")
    ap.add_argument("--wait-pids", type=lambda x: [int(p) for p in x.split(",")], default=[],
                    help=argparse.SUPPRESS)  # runs started before, counted against --jobs
    ap.add_argument("--sizes", type=parse_cases, default=[],
                    help="cases that run base and the SIZES perturbations (use another --cache)")
    ap.add_argument("--table-only", action="store_true")
    ap.add_argument("--curves", action="store_true", help="print d(t) for each case")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # H@VISC@TEND@VARIANT: one run
    args = ap.parse_args()
    if args.one:
        h, visc, t_end, variant = args.one.split("@")
        execute(args.cache, float(h), float(visc), float(t_end), variant)
        return
    if not args.table_only:
        run_all(args.cache, args.cases, args.tight, args.jobs, args.wait_pids, args.sizes)
    table(args.cache, args.cases, args.tight, args.curves, args.sizes)


if __name__ == "__main__":
    main()

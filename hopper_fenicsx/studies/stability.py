"""Stability atlas: stiff and extreme variations of the fill and the discharge, each run
with the default solver settings under a time and a memory limit, and classified.

    run.py study stability -o DIR [--quick] [--jobs N] [--only NAME,...] [--set KEY=VALUE]

From Python: `run_atlas(cases, directory)` with `CASES` (or `QUICK`). Each case runs in a
process of its own, so a crash, a hang or running out of memory is an outcome: completed,
stopped, refused, non-finite, crashed, hung, out of memory; then the physics checks of what
a completed case wrote (pressure bound, kinetic energy, rate sign, equilibrium). Outcomes,
checks and outputs are defined in docs/stability.md, "The atlas's definitions".
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import resource
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hopper_fenicsx.studies import folder_in_use
# The share of a wall next to each end left out of the pressure bound.
from hopper_fenicsx.silo.wall_measures import CORNER

ROOT = Path(__file__).resolve().parents[2]
TIME_LIMIT = 600.0  # s per case
MEMORY_LIMIT = 4 * 2 ** 30  # bytes of address space per case

SHORT = ("time.t_end=0.1", "output.times=[0.05]")  # a discharge case: the gate opening
QUIET = ("output.xdmf=false", "output.figures=false")


@dataclass(frozen=True)
class Case:
    name: str
    scene: str  # "fill" or "discharge"
    overrides: tuple = ()
    group: str = ""
    expect: str = ""  # what a user should expect (in atlas.md)

    def folder(self, directory: Path, ranks: int = 1, prune: bool = True) -> Path:
        """Where the case's run writes, under the atlas's `directory`."""
        tag = ("" if ranks == 1 else f"-{ranks}ranks") + ("" if prune else "-kept")
        return directory / "runs" / (self.name.replace(" ", "_").replace("=", "-").replace(
            "(", "").replace(")", "").replace(",", "") + tag)

    def command(self, directory: Path, ranks: int = 1, prune: bool = True) -> list[str]:
        """`ranks` > 1: under mpirun (run.py -n); `prune=False`: run.py --no-prune."""
        extra = SHORT if self.scene == "discharge" else ()
        sets = [f"--set={o}" for o in (*extra, *QUIET, *self.overrides)]
        launch = ["-n", str(ranks)] if ranks > 1 else []
        return [sys.executable, str(ROOT / "run.py"), *launch, self.scene, "-o",
                str(directory), "-q", *sets, *([] if prune else ["--no-prune"])]


def _cases() -> list[Case]:
    out = []

    def add(name, scene, *overrides, group="", expect=""):
        out.append(Case(name, scene, tuple(overrides), group, expect))

    for E in ("5e5", "5e10"):
        add(f"fill E={E}", "fill", f"material.E={E}", group="stiffness")
        add(f"discharge E={E}", "discharge", f"material.E={E}", group="stiffness")
    for nu in ("0", "0.45", "0.49", "0.499"):
        add(f"fill nu={nu}", "fill", f"material.nu={nu}", group="locking")
    add("fill nu=0.49 P1", "fill", "material.nu=0.49", "solver.degree=1", group="locking",
        expect="P1 locks as nu -> 0.5: use P2")
    add("fill phi=0 (Tresca, c=1e4)", "fill", "material.phi=0", "material.psi=0",
        "material.c=1e4", group="friction angle")
    for phi in ("10", "45", "60"):
        add(f"fill phi={phi}", "fill", f"material.phi={phi}", group="friction angle")
    add("fill psi=phi", "fill", "material.psi=30", group="dilatancy")
    add("discharge psi=phi", "discharge", "material.psi=30", group="dilatancy")
    add("discharge c=1e3", "discharge", "material.c=1e3", group="cohesion")
    add("discharge c=1e5 (an arch)", "discharge", "material.c=1e5", group="cohesion",
        expect="the cohesive arch holds: no discharge")
    for mu in ("0", "10", "1e4", "1e5"):
        add(f"discharge viscosity={mu}", "discharge", f"material.viscosity={mu}",
            group="viscosity")
    # The discharge's walls by role (Scene.boundary_with_role), whatever they are named.
    from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL
    from hopper_fenicsx.scene.spec import load_scene
    discharge = load_scene("discharge")
    walls = [discharge.boundary_with_role(role) for role in (BIN_WALL, HOPPER_WALL)]
    for mu_w in ("0", "0.1", "0.8", "1.5"):
        add(f"discharge mu_w={mu_w}", "discharge",
            *(f"boundaries.{wall}.mu_w={mu_w}" for wall in walls), group="wall friction")
    for angle in ("10", "45", "70"):
        add(f"discharge half_angle={angle}", "discharge", f"geometry.half_angle={angle}",
            group="geometry")
    for width in ("0.05", "0.6"):
        add(f"discharge outlet={width}", "discharge", f"geometry.outlet_width={width}",
            group="geometry")
    for h in ("0.1", "0.0125"):
        add(f"fill mesh_size={h}", "fill", f"geometry.mesh_size={h}", group="mesh")
    add("discharge mesh_size=0.1", "discharge", "geometry.mesh_size=0.1", group="mesh")
    add("discharge dt=1e-4", "discharge", "time.dt=1e-4", "time.t_end=0.01",
        "output.times=[0.005]", group="time step")
    add("discharge dt=0.05 (CFL 1)", "discharge", "time.dt=0.05", "time.max_cfl=1",
        group="time step")
    add("discharge rho x100", "discharge", "material.rho=1.6e5", group="loads")
    add("discharge gravity x10", "discharge", "loading.gravity=98.1", group="loads")
    add("discharge P1", "discharge", "solver.degree=1", group="degree")
    # The mu(I) rate law (docs/mu-i.md) at its extremes, at viscosity 0 (its floor then
    # rho d sqrt(g d), the law itself) unless the case is about the floor.
    mu_i = ("material.viscous=mu_i", "material.viscosity=0")
    law = "material.viscous_parameters."
    add("discharge mu_i", "discharge", *mu_i, group="mu(I)")
    # mu_s = sin(30 deg) = 0.5: an excess mu_2 - mu_s of 0.01 and of 1
    add("discharge mu_i mu_2-mu_s=0.01", "discharge", *mu_i, f"{law}mu_2=0.51", group="mu(I)")
    add("discharge mu_i mu_2-mu_s=1", "discharge", *mu_i, f"{law}mu_2=1.5", group="mu(I)")
    for I_0 in ("1e-3", "10"):
        add(f"discharge mu_i I_0={I_0}", "discharge", *mu_i, f"{law}I_0={I_0}",
            group="mu(I)")
    for d, size in (("0.1mm", "1e-4"), ("10mm", "1e-2")):
        add(f"discharge mu_i d={d}", "discharge", *mu_i, f"{law}grain_size={size}",
            group="mu(I)")
    add("discharge mu_i creep (floor 1e5)", "discharge", "material.viscous=mu_i",
        "material.viscosity=1e5", group="mu(I)",
        expect="a dense slow creep: the floor 1e5 Pa s, far above the law's excess")
    add("discharge mu_i outlet=0.05", "discharge", *mu_i, "geometry.outlet_width=0.05",
        group="mu(I)")
    add("discharge mu_i outlet=0.05 d=10mm", "discharge", *mu_i,
        "geometry.outlet_width=0.05", f"{law}grain_size=1e-2", group="mu(I)",
        expect="an outlet of 5 grains (the arching limit of real grains): the continuum "
               "has no arch without cohesion")
    return out


CASES = _cases()
QUICK = [c for c in CASES if c.name in ("fill E=5e5", "fill nu=0.499", "discharge c=1e5 (an arch)",
                                        "discharge viscosity=0", "discharge mu_w=1.5",
                                        "discharge mesh_size=0.1", "discharge mu_i")]


@dataclass
class Result:
    case: Case
    outcome: str
    status: int | None
    seconds: float
    message: str = ""
    steps: int = 0
    retries: int = 0
    iterations_per_step: float = math.nan
    checks: dict = field(default_factory=dict)
    solve_seconds: float = math.nan  # the scene's step loop (summary.json solve_time_s)
    left_out: tuple = ()  # what the scene left out (summary.json left_out)
    kept_solve_seconds: float = math.nan  # the same case with --no-prune, if run

    @property
    def pruning_saved(self) -> float:
        """The share of the step loop's time that pruning saved, against --no-prune."""
        return 1.0 - self.solve_seconds / self.kept_solve_seconds


def _limit_memory():  # in the child, before exec
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def _environment() -> dict:
    env = dict(os.environ)
    for key in [k for k in env if k.startswith(("OMPI_COMM_WORLD", "PMIX_", "PMI_"))]:
        env.pop(key)  # each case is its own MPI job
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    return env


def run_case(case: Case, directory: Path, time_limit: float = TIME_LIMIT, ranks: int = 1,
             prune: bool = True) -> Result:
    """One case in a process of its own (on `ranks` MPI ranks; `prune=False`: with
    --no-prune), classified and checked."""
    out = case.folder(directory, ranks, prune)
    start = time.perf_counter()
    try:
        done = subprocess.run(case.command(out, ranks, prune), capture_output=True, text=True,
                              timeout=time_limit, cwd=ROOT, env=_environment(),
                              preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        return Result(case, "hung", None, time.perf_counter() - start,
                      f"over the {time_limit:g} s limit")
    seconds = time.perf_counter() - start
    err = done.stderr.strip().splitlines()
    errors = [line for line in err if line.startswith("error: ")]
    if "MemoryError" in done.stderr or "std::bad_alloc" in done.stderr:
        return Result(case, "out of memory", done.returncode, seconds, err[-1] if err else "")
    # A status 1 or 2 without the program's one "error:" line did not come from it (e.g.
    # mpirun refusing to start): a crash, not an undiagnosed stop.
    undiagnosed = done.returncode in (1, 2) and not errors
    if "Traceback" in done.stderr or done.returncode not in (0, 1, 2) or undiagnosed:
        tail = err[-1] if err else f"exit {done.returncode}"
        return Result(case, "crashed", done.returncode, seconds, tail[:300])
    if done.returncode == 2:
        return Result(case, "refused", 2, seconds, errors[-1][7:] if errors else "")
    if done.returncode == 1:
        result = Result(case, "stopped", 1, seconds, errors[-1][7:300] if errors else "")
        result.checks = {"kept": float((out.parent / (out.name + ".failed")).is_dir())}
        return result
    result = Result(case, "completed", 0, seconds)
    _read_outputs(result, out)
    return result


def _read_outputs(result: Result, out: Path) -> None:
    """Finite numbers, then the physical checks (see the module docstring)."""
    from hopper_fenicsx.outputs.io import read_csv
    summary = json.loads((out / "summary.json").read_text())
    walls = read_csv(out / "wall_pressure.csv")
    history = [h for h in read_csv(out / "history.csv") if h["converged"] == 1]
    result.steps, result.retries = int(summary["steps"]), int(summary["retries"])
    result.solve_seconds = float(summary["solve_time_s"])
    result.left_out = tuple(summary.get("left_out", {}))
    result.iterations_per_step = float(summary["mean_iterations_per_step"])
    values = [v for row in walls + history for v in row.values() if isinstance(v, float)]
    if not all(math.isfinite(v) for v in values):
        result.outcome, result.message = "non-finite", "a NaN or inf in the output"
        return
    scene = _scene(out)
    rho, g = scene["material"]["rho"], scene["loading"]["gravity"]
    top = max(r["y"] for r in walls)
    names = {r["wall"] for r in walls}
    length = {w: max(r["s"] for r in walls if r["wall"] == w) for w in names}
    spread = {w: float(np.ptp([abs(r["x"]) for r in walls if r["wall"] == w])) for w in names}
    vertical = {w for w in names if spread[w] <= 1e-9 * max(length[w], 1e-300)}
    bound = [r["p_n_facet"] / (rho * g * (top - r["y"])) for r in walls
             if r["wall"] in vertical and top - r["y"] > 0.1
             and CORNER * length[r["wall"]] <= r["s"] <= (1 - CORNER) * length[r["wall"]]]
    checks = {"pressure_bound": max(bound) if bound else math.nan}
    energies = [h["kinetic_energy"] for h in history
                if isinstance(h.get("kinetic_energy"), float)]
    if energies:
        height = top - min(r["y"] for r in walls)
        checks["kinetic"] = max(energies) / max(summary["weight"] * height, 1e-300)
    rates = [h["discharge_rate"] for h in history
             if isinstance(h.get("discharge_rate"), float)]
    if rates and not scene["loading"]["quasi_static"]:
        geometry = scene["geometry"]
        width = geometry.get("outlet_width", 0.2)
        # Beverloo's rate without its constant: per unit depth through a slot (kg/s/m),
        # through a round outlet of diameter `width` the whole silo's (kg/s)
        area = width ** 2 if geometry.get("model") == "axisymmetric" else width
        scale = rho * area * math.sqrt(g * width)
        checks["rate_sign"] = float(min(rates) >= -1e-3 * scale)
        checks["final_rate"] = rates[-1] / scale
    if scene["loading"]["quasi_static"]:
        checks["equilibrium"] = summary["equilibrium_error"]
    result.checks = checks


def _scene(out: Path) -> dict:
    import tomllib
    return tomllib.loads((out / "scene.toml").read_text())


# equilibrium: 10 times the solver's default atol (of the weight, on the residual's l2
# norm), which bounds no sum of its vertical components: a fill whose later steps start
# under atol takes no iteration and keeps 7e-5 (fill nu=0.499; docs/stability.md).
PASS = {"pressure_bound": lambda v: v <= 1.0, "kinetic": lambda v: v <= 1.0,
        "rate_sign": lambda v: v == 1.0, "equilibrium": lambda v: v < 1e-4}


def failed_checks(result: Result) -> list[str]:
    return [k for k, test in PASS.items() if k in result.checks
            and math.isfinite(result.checks[k]) and not test(result.checks[k])]


def with_base(cases, overrides) -> list[Case]:
    """The cases on another base scene: `overrides` (--set-style) before each case's own,
    so that a case's variation still wins (e.g. geometry.model=axisymmetric for the round
    silo's atlas)."""
    return [dataclasses.replace(c, overrides=(*overrides, *c.overrides)) for c in cases]


def run_atlas(cases, directory: Path, jobs: int = 1, log=print,
              kept: bool = True, base: tuple = ()) -> list[Result]:
    """Every case (on the base scene changed by `base`, --set-style), then (`kept`) the
    same case with --no-prune right after it in the same job, for the time the pruning
    saves."""
    from hopper_fenicsx.outputs import io  # noqa: F401  here, in the main thread: gmsh's import sets a signal
    cases = with_base(cases, base)
    directory = Path(directory)
    (directory / "runs").mkdir(parents=True, exist_ok=True)
    results = [None] * len(cases)

    def one(i):
        results[i] = r = run_case(cases[i], directory)
        if kept and r.outcome == "completed" and r.left_out:
            r.kept_solve_seconds = run_case(cases[i], directory, prune=False).solve_seconds
        log(f"stability: {cases[i].name}: {r.outcome} in {r.seconds:.1f} s"
            + (f" ({r.message})" if r.message else ""), flush=True)

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(one, range(len(cases))))
    write_outputs(results, directory, base)
    return results


def write_outputs(results: list[Result], directory: Path, base: tuple = ()) -> None:
    keys = sorted({k for r in results for k in r.checks})
    columns = ["case", "group", "scene", "overrides", "outcome", "status", "seconds", "steps",
               "retries", "iterations_per_step", *keys, "failed_checks", "solve_seconds",
               "kept_solve_seconds", "left_out", "message"]
    with open(directory / "atlas.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, columns)
        writer.writeheader()
        for r in results:
            writer.writerow({"case": r.case.name, "group": r.case.group, "scene": r.case.scene,
                             "overrides": " ".join(r.case.overrides), "outcome": r.outcome,
                             "status": r.status, "seconds": f"{r.seconds:.2f}",
                             "steps": r.steps, "retries": r.retries,
                             "iterations_per_step": f"{r.iterations_per_step:.3g}",
                             **{k: f"{r.checks[k]:.4g}" for k in keys if k in r.checks},
                             "failed_checks": " ".join(failed_checks(r)),
                             "solve_seconds": f"{r.solve_seconds:.3g}",
                             "kept_solve_seconds": f"{r.kept_solve_seconds:.3g}",
                             "left_out": " ".join(r.left_out), "message": r.message})
    (directory / "atlas.md").write_text(report(results, base))
    plot(results, directory / "atlas.png", base)


def report(results: list[Result], base: tuple = ()) -> str:
    counts = {}
    for r in results:
        counts[r.outcome] = counts.get(r.outcome, 0) + 1
    lines = ["# Stability atlas", "",
             f"{len(results)} cases, {sum(r.seconds for r in results):.0f} s of runs: "
             + ", ".join(f"{n} {k}" for k, n in sorted(counts.items())) + ".", "",
             "Definitions: `hopper_fenicsx/studies/stability.py`. A discharge case runs the "
             "gate opening (t <= 0.1 s) after its own fill; every case has the default "
             "solver settings. *Left out*: what the case's run leaves out (summary.json "
             "`left_out`, `run.py SCENE --explain`); *saved*: the share of the step loop's "
             "time (solve_time_s, compilation excluded) that this saved against the same "
             "case with `--no-prune` (every piece kept at a zero weight), run right after "
             "it in the same job.", "",
             *([f"Base scene changed for every case: `{' '.join(base)}` (the `overrides` "
                "column of atlas.csv starts with it).", ""] if base else []),
             "| case | outcome | s | steps (retries) | it/step | p / rho g z | KE / (W H) "
             "| checks failed | left out | saved | message |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        c = r.checks

        def fmt(key):
            return f"{c[key]:.3g}" if key in c and math.isfinite(c[key]) else ""
        saved = r.pruning_saved
        lines.append(f"| {r.case.name} | {r.outcome} | {r.seconds:.1f} | {r.steps} "
                     f"({r.retries}) | {r.iterations_per_step:.3g} | {fmt('pressure_bound')} | "
                     f"{fmt('kinetic')} | {' '.join(failed_checks(r))} | "
                     f"{', '.join(r.left_out)} | "
                     f"{f'{100 * saved:.0f}%' if math.isfinite(saved) else ''} | "
                     f"{r.message or r.case.expect} |")
    return "\n".join(lines) + "\n"


COLOURS = {"completed": "#2b8a3e", "stopped": "#e8a317", "refused": "#888888",
           "non-finite": "#c92a2a", "crashed": "#c92a2a", "hung": "#862e9c",
           "out of memory": "#862e9c"}


def plot(results: list[Result], path: Path, base: tuple = ()) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 0.28 * len(results) + 1.2))
    names = [r.case.name for r in results][::-1]
    seconds = [max(r.seconds, 0.1) for r in results][::-1]
    colours = [COLOURS.get(r.outcome, "k") for r in results][::-1]
    hatches = ["//" if failed_checks(r) else "" for r in results][::-1]
    bars = ax.barh(range(len(results)), seconds, color=colours)
    for bar, hatch in zip(bars, hatches):
        bar.set_hatch(hatch)
    ax.set_yticks(range(len(results)), names, fontsize=7)
    ax.set_xscale("log")
    ax.set_xlabel("run time (s, one core)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in COLOURS.values()]
    ax.legend(handles, list(COLOURS), fontsize=7, loc="lower right")
    ax.set_title("Stability atlas: outcome (colour), a physical check failed (hatched)"
                 + (f"\nevery case with {' '.join(base)}" if base else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="run.py study stability",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", required=True)
    parser.add_argument("--quick", action="store_true", help="the suite's small set")
    parser.add_argument("--jobs", type=int, default=1, help="cases at once (one core each)")
    parser.add_argument("--only", default="", help="comma-separated case names")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="a base scene override for every case")
    args = parser.parse_args(argv)
    cases = QUICK if args.quick else CASES
    if args.only:
        wanted = [n.strip() for n in args.only.split(",")]
        unknown = [n for n in wanted if n not in {c.name for c in CASES}]
        if unknown:
            print(f"error: --only: no case named {unknown[0]!r}", file=sys.stderr)
            return 2
        cases = [c for c in CASES if c.name in wanted]
    if args.overrides:
        from hopper_fenicsx.errors import SceneError
        from hopper_fenicsx.scene.spec import load_scene
        try:  # a bad base: one line and exit 2 before any case runs
            for scene in sorted({c.scene for c in cases}):
                load_scene(scene, list(args.overrides))
        except SceneError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    output = Path(args.output)
    refusal = folder_in_use(output)
    if refusal:
        print(refusal, file=sys.stderr)
        return 2
    run_atlas(cases, output, jobs=max(1, args.jobs), base=tuple(args.overrides))
    return 0

"""Flow-pattern chart: the discharge's flow pattern over the hopper half-angle and the hopper
wall's friction, for the wedge (plane) and the cone (round) hopper.

    run.py study flow-pattern -o DIR [--quick] [--t-end T]

From Python: `run_study(directory, half_angles, mu_ws, models)`. Each point is the paper's
discharge with the half-angle and the hopper wall's mu_w set, its pattern read off the last
state (silo.flow_pattern), drawn against Jenike's conical bound (Arnold and McLean). What is
and is not drawn: docs/silo-design.md, "The flow-pattern chart's definitions".
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from mpi4py import MPI

from hopper_fenicsx.studies import folder_in_use

HALF_ANGLES = (10.0, 20.0, 30.0, 45.0, 60.0)
MU_WS = (0.1, 0.25, 0.4, 0.6)
MODELS = ("full", "axisymmetric")
QUICK = {"half_angles": (20.0, 60.0), "mu_ws": (0.1, 0.6), "models": ("full",)}
T_END = 0.2
SHAPES = {"full": "wedge (plane)", "axisymmetric": "cone (round)"}


@dataclass
class Point:
    model: str
    half_angle: float
    mu_w: float
    pattern: str = ""  # "mass flow", "funnel flow", or what stopped the run
    stagnant_share: float = math.nan
    wall_sliding_share: float = math.nan
    outlet_speed: float = math.nan
    runtime_s: float = math.nan

    @property
    def name(self) -> str:
        return f"{self.model}_beta{self.half_angle:g}_mu{self.mu_w:g}"


def run_point(point: Point, directory: Path, t_end: float = T_END, comm=MPI.COMM_WORLD):
    """Run one point into directory/runs/NAME and fill in its pattern."""
    from hopper_fenicsx.errors import SceneError, SolverError
    from hopper_fenicsx import load_scene, run_scene
    from hopper_fenicsx.scene.geometry import HOPPER_WALL
    hopper_wall = load_scene("discharge").boundary_with_role(HOPPER_WALL)
    scene = load_scene("discharge", [
        f"geometry.model={point.model}", f"geometry.half_angle={point.half_angle:g}",
        f"boundaries.{hopper_wall}.mu_w={point.mu_w:g}", f"time.t_end={t_end:g}",
        "output.times=[]", "output.xdmf=false", "output.figures=false"])
    try:
        result = run_scene(scene, directory / "runs" / point.name, comm, quiet=True)
    except (SolverError, SceneError) as err:
        point.pattern = f"stopped: {str(err).split(';')[0]}"
        return point
    flow = result.summary.get("flow_pattern")
    point.runtime_s = result.summary["runtime_s"]
    if flow is None:
        point.pattern = "no outflow"
        return point
    point.pattern = flow["pattern"]
    point.stagnant_share = flow["stagnant_share"]
    point.wall_sliding_share = flow["wall_sliding_share"]
    point.outlet_speed = flow["outlet_speed"]
    return point


def run_study(directory, half_angles=HALF_ANGLES, mu_ws=MU_WS, models=MODELS,
              t_end: float = T_END, comm=MPI.COMM_WORLD, log=print) -> list[Point]:
    """Every (model, half-angle, mu_w) point; the outputs written on rank 0."""
    directory = Path(directory)
    points = [Point(m, b, mu) for m in models for b in half_angles for mu in mu_ws]
    for i, point in enumerate(points, 1):
        run_point(point, directory, t_end, comm)
        if comm.rank == 0:
            log(f"flow-pattern: {i}/{len(points)} {point.name}: {point.pattern}")
    if comm.rank == 0:
        write_outputs(points, directory)
    return points


def boundary_between(points: list[Point], model: str) -> dict:
    """mu_w -> (the largest half-angle in mass flow, the smallest in funnel flow) among
    the model's points: where the computed boundary lies at each friction."""
    out = {}
    for mu in sorted({p.mu_w for p in points if p.model == model}):
        row = [p for p in points if p.model == model and p.mu_w == mu]
        mass = [p.half_angle for p in row if p.pattern == "mass flow"]
        funnel = [p.half_angle for p in row if p.pattern == "funnel flow"]
        out[mu] = (max(mass) if mass else math.nan, min(funnel) if funnel else math.nan)
    return out


def read_points(path) -> list[Point]:
    """The points of a study's flow_pattern.csv (to redraw its chart)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    numbers = {"half_angle", "mu_w", "stagnant_share", "wall_sliding_share", "outlet_speed",
               "runtime_s"}
    return [Point(**{k: float(v) if k in numbers else v for k, v in r.items()}) for r in rows]


def write_outputs(points: list[Point], directory: Path) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / "flow_pattern.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(asdict(points[0])))
        writer.writeheader()
        for p in points:
            writer.writerow(asdict(p))
    (directory / "flow_pattern.md").write_text(report(points))
    plot(points, directory / "flow_pattern.png")


def report(points: list[Point]) -> str:
    from hopper_fenicsx.silo.references import jenike_conical_bound
    lines = ["# Flow pattern against half-angle and wall friction", "",
             "| hopper | half-angle (deg) | mu_w | pattern | at rest (% of hopper) | "
             "wall sliding (%) | outlet speed (m/s) |", "|---|---|---|---|---|---|---|"]
    for p in points:
        lines.append(f"| {SHAPES[p.model]} | {p.half_angle:g} | {p.mu_w:g} | {p.pattern} | "
                     f"{100 * p.stagnant_share:.1f} | {100 * p.wall_sliding_share:.0f} | "
                     f"{p.outlet_speed:.4g} |")
    lines += ["", "Where the computed boundary lies (the steepest funnel-flow point and the "
              "flattest mass-flow point at each friction):", "",
              "| hopper | mu_w | mass flow up to (deg) | funnel flow from (deg) | "
              "Jenike cone bound (deg) |", "|---|---|---|---|---|"]
    for model in dict.fromkeys(p.model for p in points):
        for mu, (mass, funnel) in boundary_between(points, model).items():
            jenike = jenike_conical_bound(mu, 30.0) if model == "axisymmetric" else math.nan
            lines.append(f"| {SHAPES[model]} | {mu:g} | {_deg(mass)} | {_deg(funnel)} | "
                         f"{_deg(float(jenike), '.1f')} |")
    return "\n".join(lines + [""])


def _deg(value: float, spec: str = "g") -> str:
    return format(value, spec) if math.isfinite(value) else "-"


def plot(points: list[Point], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from hopper_fenicsx.silo.references import jenike_conical_bound
    models = list(dict.fromkeys(p.model for p in points))
    fig, axes = plt.subplots(1, len(models), figsize=(5.6 * len(models), 4.8), squeeze=False)
    for ax, model in zip(axes[0], models):
        mine = [p for p in points if p.model == model]
        for pattern, style in (("mass flow", dict(marker="o", color="tab:blue")),
                               ("funnel flow", dict(marker="x", color="tab:red"))):
            sel = [p for p in mine if p.pattern == pattern]
            ax.scatter([p.half_angle for p in sel], [p.mu_w for p in sel], s=55,
                       label=f"computed: {pattern}", **style)
            for p in sel:
                if pattern == "funnel flow":
                    ax.annotate(f"{100 * p.stagnant_share:.0f} / "
                                f"{100 * p.wall_sliding_share:.0f}",
                                (p.half_angle, p.mu_w), xytext=(4, 5),
                                textcoords="offset points", fontsize=6.5, color="tab:red")
        other = [p for p in mine if p.pattern not in ("mass flow", "funnel flow")]
        if other:
            ax.scatter([p.half_angle for p in other], [p.mu_w for p in other], s=55,
                       marker="s", facecolors="none", edgecolors="0.4",
                       label="did not complete")
        if model == "axisymmetric":
            mu = np.linspace(0.0, 0.8, 100)
            ax.plot(jenike_conical_bound(mu, 30.0), mu, "k-", lw=1.2,
                    label=r"Jenike's cone bound, $\delta = \phi$ = 30$^\circ$")
        ax.set_xlim(0, 65)
        ax.set_ylim(0, 0.75)
        ax.set_xlabel(r"hopper half-angle $\beta$ (deg)")
        ax.set_ylabel(r"hopper wall friction $\mu_w$")
        ax.set_title(SHAPES[model])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    fig.suptitle("Flow pattern of the discharge; at a funnel-flow point: % of the hopper at "
                 "rest / % of its wall sliding. EN 1991-4's Figure 3.5 not drawn", fontsize=9.5)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="run.py study flow-pattern",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", required=True)
    parser.add_argument("--quick", action="store_true",
                        help="4 wedge points (about a minute on 2 ranks)")
    parser.add_argument("--t-end", type=float, default=T_END)
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD
    output = Path(args.output)
    refusal = folder_in_use(output)
    if refusal:
        if comm.rank == 0:
            print(refusal, file=sys.stderr)
        return 2
    if not args.t_end > 0:
        if comm.rank == 0:
            print("error: --t-end: must be positive", file=sys.stderr)
        return 2
    kwargs = QUICK if args.quick else {}
    run_study(output, t_end=args.t_end, comm=comm, **kwargs)
    return 0

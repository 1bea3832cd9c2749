"""The eccentric discharge study of docs/eccentric-discharge.md: a round 3-D run's report.md
and figures/eccentric.png (silo.eccentric_check) made again from its folder, for runs
finished before the check existed or with another of its settings; and a summary line per
depth of the bin wall's circumferential spread.

    run.py -n 2 discharge_3d -o E40 --set geometry.outlet_offset=0.4 \\
        --set time.t_end=0.3 --set "output.times=[0.05,0.1,0.2,0.3]"
    run.py discharge -o P40 --set geometry.outlet_offset=0.4 --set time.t_end=0.3 \\
        --set "output.times=[0.05,0.1,0.2,0.3]"
    /usr/bin/python3 benchmarks/eccentric_discharge.py E40 [E25 P40 ...]

Writes only into run folders that hopper-fenicsx made (their marker file), as the run
itself would have.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hopper_fenicsx import load_scene  # noqa: E402
from hopper_fenicsx.outputs.io import MARKER, read_csv  # noqa: E402
from hopper_fenicsx.outputs.report import write_report  # noqa: E402
from hopper_fenicsx.scene.geometry import BIN_WALL, BinHopper  # noqa: E402
from hopper_fenicsx.silo.eccentric_check import DEPTHS, EccentricCheck, applies  # noqa: E402
from hopper_fenicsx.silo.references import janssen_pressure  # noqa: E402
from hopper_fenicsx.silo.wall_measures import right_side  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="finished round 3-D run folders")
    args = parser.parse_args()
    for folder in map(Path, args.runs):
        if not (folder / MARKER).is_file():
            sys.exit(f"{folder}: not a hopper-fenicsx run folder (no {MARKER}); left as it is")
        scene = load_scene(str(folder / "scene.toml"))
        if isinstance(scene.geometry, BinHopper) and scene.geometry.model == "full":
            plane(folder, scene)
            continue
        if not applies(scene):
            sys.exit(f"{folder}: not a round 3-D silo with a bin wall and phi > 0, "
                     "nor a plane full model")
        rows = read_csv(folder / "wall_pressure.csv")
        written = write_report(folder, scene, rows, figure=True)
        check = EccentricCheck(scene, rows)
        print(f"{folder}: outlet offset {scene.geometry.outlet_offset:g} m; wrote "
              + ", ".join(str(p.relative_to(folder)) for p in written))
        for share in DEPTHS:
            for t in check.times:
                r = check.rings[(share, t)]
                low, high = r.channel_arc()
                print(f"    depth {r.depth:.2f} m, t = {t:g} s: p_n {np.nanmin(r.p_n) / 1e3:.2f}"
                      f" to {np.nanmax(r.p_n) / 1e3:.2f} kPa (mean {np.nanmean(r.p_n) / 1e3:.2f}"
                      f"); sliding arc {high - low:.0f} deg")


def plane(folder: Path, scene) -> None:
    """The plane counterpart: each bin wall's p_n at the depths of DEPTHS (linear between
    stations), at each output time, against Janssen's filling pressure."""
    g, m, wall = scene.geometry, scene.material, scene.boundary_with_role(BIN_WALL)
    rows = [r for r in read_csv(folder / "wall_pressure.csv") if r["wall"] == wall]
    left, right = g.wall_angles
    print(f"{folder}: plane, outlet offset {g.outlet_offset:g} m (hopper walls at {left:.1f}"
          f" and {right:.1f} deg); bin wall p_n, kPa: left / right (right/left - 1; "
          "Janssen)")
    for t in sorted({r["time"] for r in rows}):
        at_t = [r for r in rows if r["time"] == t]
        cells = []
        for share in DEPTHS:
            y = g.top_y - share * g.fill_height
            p = [_at(y, [r for r in at_t if right_side(r, g.outlet_offset) == side])
                 for side in (False, True)]
            janssen = janssen_pressure(share * g.fill_height, m.rho, scene.loading.gravity,
                                       g.hydraulic_radius, scene.boundaries[wall].mu_w,
                                       m.lateral_pressure_ratio)
            cells.append(f"{p[0] / 1e3:.2f} / {p[1] / 1e3:.2f} ({p[1] / p[0] - 1:+.1%}; "
                         f"{janssen / 1e3:.2f})")
        print(f"    t = {t:g} s: " + "   ".join(f"depth {s_:g} H: {c}"
                                               for s_, c in zip(DEPTHS, cells)))
    print(f"    wrote {_plane_figure(folder, scene, rows).relative_to(folder)}")


def _plane_figure(folder: Path, scene, rows: list[dict]) -> Path:
    """Both bin walls' p_n (facet means) against height at the first and the last output
    time, with Janssen's filling pressure."""
    from hopper_fenicsx.outputs.figures import pyplot, save
    g, m, wall = scene.geometry, scene.material, scene.boundary_with_role(BIN_WALL)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 6.0))
    times = sorted({r["time"] for r in rows})
    for t, colour in ((times[0], "C0"), (times[-1], "C3")):
        for right, style in ((False, "--"), (True, "-")):
            side = sorted((r for r in rows if r["time"] == t
                           and right_side(r, g.outlet_offset) == right), key=lambda r: r["y"])
            ax.plot([_pressure(r) / 1e3 for r in side], [r["y"] for r in side], style,
                    color=colour, label=f"t = {t:g} s, {'right' if right else 'left'} wall")
    y = np.linspace(g.transition_y, g.top_y, 100)
    janssen = janssen_pressure(g.top_y - y, m.rho, scene.loading.gravity, g.hydraulic_radius,
                               scene.boundaries[wall].mu_w, m.lateral_pressure_ratio)
    ax.plot(janssen / 1e3, y, ":", color="k",
            label=f"Janssen (filling, K = {m.lateral_pressure_ratio:.3f})")
    ax.set_xlabel("bin-wall normal pressure p_n (kPa, facet means)")
    ax.set_ylabel("height above the outlet y (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    left, right = g.wall_angles
    return save(fig, folder / "figures" / "eccentric_plane.png",
                f"{scene.name}: outlet offset {g.outlet_offset:g} m, hopper walls at "
                f"{left:.0f} and {right:.0f} deg")


def _pressure(row: dict) -> float:
    return float(row.get("p_n_facet", row["p_n"]))


def _at(y: float, rows: list[dict]) -> float:
    order = sorted(rows, key=lambda r: r["y"])
    return float(np.interp(y, [r["y"] for r in order], [_pressure(r) for r in order]))


if __name__ == "__main__":
    main()

"""A 3-D round silo's wall pressures against the axisymmetric run of the same scene: per
wall and output time, the facet means' mean over each depth band of equal height, the
section's interpolated at the same stations, and their gap as a share of the section's
largest pressure on that wall (docs/three-d.md, "The 3-D discharge").

    run.py -n 2 discharge_3d -o D3
    run.py discharge_3d --set geometry.model=axisymmetric -o AXI
    /usr/bin/python3 benchmarks/compare_3d_section.py D3 AXI [--bands 8,4]
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hopper_fenicsx import load_scene  # noqa: E402
from hopper_fenicsx.outputs.io import read_csv  # noqa: E402
from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL  # noqa: E402
from hopper_fenicsx.silo.wall_measures import depth_band_gaps  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("solid", help="the 3-D run's folder")
    parser.add_argument("section", help="the axisymmetric run's folder")
    parser.add_argument("--bands", default="8,4", help="depth bands on the bin, hopper wall")
    args = parser.parse_args()
    # The walls by their role in the 3-D run's own scene, whatever their names.
    scene = load_scene(str(Path(args.solid) / "scene.toml"))
    walls = [scene.boundary_with_role(role) for role in (BIN_WALL, HOPPER_WALL)]
    bands = dict(zip(walls, (int(b) for b in args.bands.split(","))))
    solid = read_csv(Path(args.solid) / "wall_pressure.csv")
    section = read_csv(Path(args.section) / "wall_pressure.csv")
    times = sorted({r["time"] for r in solid} & {r["time"] for r in section})
    for t in times:
        for wall in (w for w in walls if w):
            rows = [[r for r in table if r["wall"] == wall and r["time"] == t]
                    for table in (solid, section)]
            if not all(rows):
                continue
            gaps = depth_band_gaps(*rows, bands[wall])
            print(f"t = {t:g} s, {wall}: worst band {max(abs(g[-1]) for g in gaps):.1%} "
                  "of the largest; the lowest band "
                  f"{gaps[0][-1]:+.1%}, the others within {max(abs(g[-1]) for g in gaps[1:]):.1%}")
            for low, high, _, a, b, gap in gaps:
                print(f"    z {low:.3f}-{high:.3f} m  3-D {a:9.0f} Pa  section {b:9.0f} Pa  "
                      f"{gap:+.1%}")

if __name__ == "__main__":
    main()

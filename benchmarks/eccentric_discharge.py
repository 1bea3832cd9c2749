"""The eccentric discharge study of docs/eccentric-discharge.md: a round 3-D run's report.md
and figures/eccentric.png (silo.eccentric_check) made again from its folder, for runs
finished before the check existed or with another of its settings; and a summary line per
depth of the bin wall's circumferential spread.

    run.py -n 2 discharge_3d -o E40 --set geometry.outlet_offset=0.4 \\
        --set time.t_end=0.3 --set "output.times=[0.05,0.1,0.2,0.3]"
    /usr/bin/python3 benchmarks/eccentric_discharge.py E40 [E25 ...]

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
from hopper_fenicsx.silo.eccentric_check import DEPTHS, EccentricCheck, applies  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="finished round 3-D run folders")
    args = parser.parse_args()
    for folder in map(Path, args.runs):
        if not (folder / MARKER).is_file():
            sys.exit(f"{folder}: not a hopper-fenicsx run folder (no {MARKER}); left as it is")
        scene = load_scene(str(folder / "scene.toml"))
        if not applies(scene):
            sys.exit(f"{folder}: not a round 3-D silo with a bin wall and phi > 0")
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


if __name__ == "__main__":
    main()

"""report.md and its figure: a bin-hopper run's design check (silo.design, figures/design.png),
or a round 3-D silo's around its circumference (silo.eccentric_check, figures/eccentric.png),
written into its run folder."""
from __future__ import annotations

from pathlib import Path

from hopper_fenicsx.silo import eccentric_check
from hopper_fenicsx.silo.design import DesignCheck, applies, flow_section


def kind(scene) -> str | None:
    """Which report a run of `scene` writes: "round_3d" (the circumferential check and
    figures/eccentric.png), "design" (zone by zone, figures/design.png) or None."""
    if eccentric_check.applies(scene):
        return "round_3d"
    return "design" if applies(scene) else None


def write_report(directory: Path, scene, wall_rows: list[dict], figure: bool = True,
                 flow: dict | None = None) -> list:
    """report.md (and figures/design.png) into `directory`; the paths written, none where
    the report does not apply. `flow`: the run's flow pattern (flow_pattern.py), if read."""
    if not wall_rows:
        return []
    if eccentric_check.applies(scene):
        return _write_round_3d(Path(directory), scene, wall_rows, figure)
    if not applies(scene):
        return []
    check = DesignCheck(scene, wall_rows)
    path = Path(directory) / "report.md"
    path.write_text(check.markdown() + flow_section(flow))
    written = [path]
    if figure:
        from hopper_fenicsx.outputs.design_figure import plot_design  # matplotlib on use
        written.append(plot_design(Path(directory) / "figures" / "design.png", check))
    return written


def _write_round_3d(directory: Path, scene, wall_rows: list[dict], figure: bool) -> list:
    check = eccentric_check.EccentricCheck(scene, wall_rows)
    path = directory / "report.md"
    path.write_text(check.markdown())
    written = [path]
    if figure:
        from hopper_fenicsx.outputs.eccentric_figure import plot_eccentric
        written.append(plot_eccentric(directory / "figures" / "eccentric.png", check))
    return written

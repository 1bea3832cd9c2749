"""report.md and figures/design.png: a bin-hopper run's design check (silo.design) written
into its run folder."""
from __future__ import annotations

from pathlib import Path

from hopper_fenicsx.silo.design import DesignCheck, applies, flow_section


def write_report(directory: Path, scene, wall_rows: list[dict], figure: bool = True,
                 flow: dict | None = None) -> list:
    """report.md (and figures/design.png) into `directory`; the paths written, none where
    the report does not apply. `flow`: the run's flow pattern (flow_pattern.py), if read."""
    if not applies(scene) or not wall_rows:
        return []
    check = DesignCheck(scene, wall_rows)
    path = Path(directory) / "report.md"
    path.write_text(check.markdown() + flow_section(flow))
    written = [path]
    if figure:
        from hopper_fenicsx.outputs.design_figure import plot_design  # matplotlib on use
        written.append(plot_design(Path(directory) / "figures" / "design.png", check))
    return written

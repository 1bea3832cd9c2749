"""A 3-D run's developed wall map (figures/wall_map.png): each wall unrolled, its facet-mean
normal pressure over the angle around the z axis and the height, at up to three output
times, so that what a section cannot show (a square bin's corners, an eccentric flow
channel's low-pressure strip) shows as a pattern around the wall."""
from __future__ import annotations

from pathlib import Path

import numpy as np

MAP_TIMES = 3  # the rows of the map: the first, a middle and the last output time
THETA_BINS = 24  # 15 degrees a cell around the wall


def _binned_means(theta: np.ndarray, z: np.ndarray, p: np.ndarray):
    """(theta edges, z edges, mean of p per cell, NaN where a cell has no station)."""
    rows = int(np.clip(len(p) // (4 * THETA_BINS), 4, 60))
    theta_edges = np.linspace(0.0, 360.0, THETA_BINS + 1)
    z_edges = np.linspace(z.min(), z.max(), rows + 1)
    i = np.clip(np.digitize(z, z_edges) - 1, 0, rows - 1)
    j = np.clip(np.digitize(theta, theta_edges) - 1, 0, THETA_BINS - 1)
    total = np.zeros((rows, THETA_BINS))
    count = np.zeros((rows, THETA_BINS))
    np.add.at(total, (i, j), p)
    np.add.at(count, (i, j), 1.0)
    with np.errstate(invalid="ignore"):
        return theta_edges, z_edges, np.where(count > 0, total / np.maximum(count, 1), np.nan)


def plot_wall_map(path: Path, rows: list[dict], walls: list[str], scene) -> Path | None:
    """Per (output time, wall): p_n_facet (kPa) over (theta, z), the stations' mean in each
    cell of a grid (THETA_BINS around, about four stations a cell up the wall); None when the
    rows are a section's (no z)."""
    from hopper_fenicsx.outputs.figures import pyplot, select_times
    if not rows or "z" not in rows[0] or not walls:
        return None
    plt = pyplot()
    times = select_times(sorted({r["time"] for r in rows}), MAP_TIMES)
    fig, axes = plt.subplots(len(times), len(walls), figsize=(4.6 * len(walls),
                                                            3.2 * len(times)), squeeze=False)
    for i, t in enumerate(times):
        for j, wall in enumerate(walls):
            ax = axes[i][j]
            sel = [r for r in rows if r["wall"] == wall and r["time"] == t]
            theta = np.array([r["theta"] for r in sel])
            z = np.array([r["z"] for r in sel])
            p = np.array([r["p_n_facet"] for r in sel]) / 1e3
            if len(sel) >= 3 and np.ptp(z) > 0:
                grid = _binned_means(theta, z, p)
                # The colour range spans the bulk (2-98% of the cells): a corner's peak
                # would wash the rest of the wall into one colour.
                low, high = np.nanpercentile(grid[2], [2, 98])
                shown = ax.pcolormesh(grid[0], grid[1], grid[2], vmin=low, vmax=high,
                                      cmap="viridis", shading="flat")
                fig.colorbar(shown, ax=ax, label="$p_n$ (kPa)")
            ax.set_title(f"{wall.replace('_', ' ')}, t = {t:g} s", fontsize=9)
            ax.set_xlabel(r"angle around the axis $\theta$ (degrees)")
            ax.set_ylabel("height z (m)")
            ax.set_xlim(0, 360)
    fig.suptitle(f"{scene.name}: the walls unrolled, facet-mean normal pressure")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

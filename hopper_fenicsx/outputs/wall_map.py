"""A 3-D run's developed wall map (figures/wall_map.png): each wall unrolled, its facet-mean
normal pressure over the angle around the z axis and the height (a flat floor in plan), at
up to three output times, so that what a section cannot show (a square bin's corners, an eccentric flow
channel's low-pressure strip) shows as a pattern around the wall."""
from __future__ import annotations

from pathlib import Path

import numpy as np

MAP_TIMES = 3  # the rows of the map: the first, a middle and the last output time
THETA_BINS = 24  # 15 degrees a cell around the wall
PLAN_CELLS = 24  # at most, a horizontal wall's cells along x and along y


def _binned_means(u: np.ndarray, v: np.ndarray, p: np.ndarray, u_range=(0.0, 360.0),
                  columns: int = THETA_BINS, rows: int | None = None):
    """(u edges, v edges, mean of p per cell, NaN where a cell has no station): `columns`
    cells over u_range (the angle, by default), `rows` along v (by default about four
    stations a cell)."""
    rows = rows or int(np.clip(len(p) // (4 * columns), 4, 60))
    u_edges = np.linspace(*u_range, columns + 1)
    v_edges = np.linspace(v.min(), v.max(), rows + 1)
    i = np.clip(np.digitize(v, v_edges) - 1, 0, rows - 1)
    j = np.clip(np.digitize(u, u_edges) - 1, 0, columns - 1)
    total = np.zeros((rows, columns))
    count = np.zeros((rows, columns))
    np.add.at(total, (i, j), p)
    np.add.at(count, (i, j), 1.0)
    with np.errstate(invalid="ignore"):
        return u_edges, v_edges, np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _is_level(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> bool:
    """Whether a wall is horizontal (a flat floor): its heights one to round-off."""
    return np.ptp(z) <= 1e-9 * max(np.ptp(x), np.ptp(y), 1e-300)


def plot_wall_map(path: Path, rows: list[dict], walls: list[str], scene) -> Path | None:
    """Per (output time, wall): p_n_facet (kPa) over (theta, z), the stations' mean in each
    cell of a grid (THETA_BINS around, about four stations a cell up the wall), a horizontal
    wall's over (x, y) in plan; None when the rows are a section's (no z)."""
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
            theta, x, y, z = (np.array([r[k] for r in sel]) for k in ("theta", "x", "y", "z"))
            p = np.array([r["p_n_facet"] for r in sel]) / 1e3
            level = len(sel) >= 3 and _is_level(x, y, z)
            if len(sel) >= 3:
                # A horizontal wall in plan (x, y); any other unrolled (theta, z).
                cells = int(np.clip(np.sqrt(len(sel) / 4.0), 2, PLAN_CELLS))
                grid = (_binned_means(x, y, p, (x.min(), x.max()), cells, cells) if level
                        else _binned_means(theta, z, p))
                # The colour range spans the bulk (2-98% of the cells): a corner's peak
                # would wash the rest of the wall into one colour.
                low, high = np.nanpercentile(grid[2], [2, 98])
                shown = ax.pcolormesh(grid[0], grid[1], grid[2], vmin=low, vmax=high,
                                      cmap="viridis", shading="flat")
                fig.colorbar(shown, ax=ax, label="$p_n$ (kPa)")
            ax.set_title(f"{wall.replace('_', ' ')}, t = {t:g} s" + (", in plan" if level
                                                                      else ""), fontsize=9)
            if level:
                ax.set_xlabel("x (m)")
                ax.set_ylabel("y (m)")
                ax.set_aspect("equal")
            else:
                ax.set_xlabel(r"angle around the axis $\theta$ (degrees)")
                ax.set_ylabel("height z (m)")
                ax.set_xlim(0, 360)
    fig.suptitle(f"{scene.name}: the walls unrolled, facet-mean normal pressure")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

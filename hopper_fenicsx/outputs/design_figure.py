"""figures/design.png: a bin-hopper run's wall pressures against EN 1991-4's filling and
discharge pressures, with the discharge overpressure factor (silo.design.DesignCheck)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hopper_fenicsx.outputs.figures import pyplot, save
from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL


def plot_design(path: Path, check) -> Path:
    """figures/design.png of a design.DesignCheck: bin and hopper wall pressure against
    height, computed (filling state, discharge envelope) over EN 1991-4's filling and
    discharge pressures, and the discharge overpressure factor against height."""
    plt = pyplot()
    scene = check.scene
    g = check.geometry
    fig, axes = plt.subplots(1, 3, figsize=(14, 5.2), gridspec_kw={"width_ratios": [1, 1, 0.9]})
    panels = ((BIN_WALL, check.en_bin, (g.transition_y, g.top_y)),
              (HOPPER_WALL, check.en_hopper, (0.0, g.transition_y)))
    for ax, (wall, en, (low, high)) in zip(axes, panels):
        y_en = np.linspace(low, high, 200)
        ax.plot(en(y_en) / 1e3, y_en, "-", color="tab:blue", lw=1.3, label="EN filling")
        ax.plot(en(y_en, discharge=True) / 1e3, y_en, "-", color="tab:red", lw=1.3,
                label="EN discharge")
        y, filling = check.profile(wall)
        ax.plot(filling / 1e3, y, "o", ms=2.8, color="tab:blue",
                label=f"computed filling (t = {check.filling_time:g} s)")
        if check.discharge_times:
            _, envelope = check.profile(wall, discharge=True)
            ax.plot(envelope / 1e3, y, "s", ms=2.8, color="tab:red",
                    label="computed discharge (envelope)")
            switch, _, switch_y = check.switch() if wall == HOPPER_WALL else (np.nan,) * 3
            if np.isfinite(switch):
                ax.plot(switch / 1e3, switch_y, "*", ms=11, mfc="none", color="k",
                        label=f"switch pressure ({switch / 1e3:.1f} kPa)")
                ax.axhspan(check.corner_low, g.transition_y, color="0.85", zorder=0,
                           label="corner, reported apart")
        ax.set_xlabel("wall normal pressure $p_n$ (kPa)")
        ax.set_ylabel("height y (m)")
        ax.set_title(wall.replace("_", " "))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="best")
    ax = axes[2]
    if check.discharge_times:
        factors = check.overpressure()
        for wall, colour in ((BIN_WALL, "tab:green"), (HOPPER_WALL, "tab:purple")):
            y, computed, en = factors[wall]
            ax.plot(computed, y, ".", ms=3.5, color=colour,
                    label=f"computed, {wall.replace('_', ' ')}")
            ax.plot(en, y, "-", color=colour, lw=1.3, label=f"EN, {wall.replace('_', ' ')}")
        ax.axvline(1.0, color="0.6", lw=0.8)
        ax.legend(fontsize=7.5, loc="best")
    else:
        ax.text(0.5, 0.5, "no discharge in this run", ha="center", va="center",
                transform=ax.transAxes, color="0.4")
    ax.axhline(g.transition_y, color="0.7", lw=0.8, ls="--")
    ax.set_xlabel("discharge / filling pressure")
    ax.set_ylabel("height y (m)")
    ax.set_title("overpressure factor")
    ax.grid(alpha=0.3)
    return save(fig, path, f"{scene.name}: wall pressures against EN 1991-4 "
                            f"({check.forms_used()})")

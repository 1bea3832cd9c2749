"""figures/eccentric.png: a round 3-D silo's bin-wall pressure around the circumference at
three depths, filling and discharge, over EN 1991-4's p_hf and its flow channel's p_hce
and p_hae, with the wall's sliding speed that the computed channel is read from
(silo.eccentric_check.EccentricCheck)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hopper_fenicsx.outputs.figures import pyplot, save
from hopper_fenicsx.silo.eccentric_check import BESIDE, DEPTHS


def plot_eccentric(path: Path, check) -> Path:
    plt = pyplot()
    # The panels, and a row under them for one legend that hides no curve.
    fig, axes = plt.subplots(2, len(DEPTHS), figsize=(5.0 * len(DEPTHS), 5.4), squeeze=False,
                             gridspec_kw={"height_ratios": [1.0, 0.16]})
    key = fig.add_subplot(axes[1, 0].get_gridspec()[1, :])
    for ax in axes[1]:
        ax.remove()
    key.axis("off")
    labelled = {}
    for ax, share in zip(axes[0], DEPTHS):
        filling = check.rings[(share, check.filling_time)]
        ax.plot(filling.angle, filling.p_n / 1e3, "o-", ms=3, lw=0.8, color="tab:blue",
                label=f"computed filling (t = {check.filling_time:g} s)")
        en = check.en(filling.depth, min(check.channels))
        ax.axhline(en["p_hf"] / 1e3, color="tab:blue", lw=1.2, ls="--", label="EN p_hf")
        if check.discharges:
            flowing = check.rings[(share, check.discharge_time)]
            ax.plot(flowing.angle, flowing.p_n / 1e3, "s-", ms=3, lw=0.8, color="tab:red",
                    label=f"computed discharge (t = {check.discharge_time:g} s)")
            low, high = flowing.channel_arc()
            if math.isfinite(low) and high - low < 360.0 - 1e-9:
                ax.axvspan(low, high, color="tab:red", alpha=0.08,
                           label="computed channel (wall sliding)")
                G = check.nearest_channel(high - low)
                en = check.en(flowing.depth, G)
                half = math.degrees(check.channels[G].theta_c)
                ax.plot([-half, half], [en["p_hce"] / 1e3] * 2, color="tab:red", lw=2,
                        label=f"EN p_hce, r_c / r = {G:g}")
                for side in (-1, 1):
                    edge = side * half
                    ax.plot([edge, edge + side * BESIDE], [en["p_hae"] / 1e3] * 2,
                            color="tab:orange", lw=2, label="EN p_hae" if side < 0 else None)
            speed = ax.twinx()
            speed.plot(flowing.angle, flowing.v_t, ":", color="0.4", lw=1.0)
            speed.set_ylabel("wall sliding speed (m/s), dotted", color="0.4", fontsize=8)
            speed.set_ylim(bottom=0)
        ax.set_xlim(-180, 180)
        ax.set_xticks(np.arange(-180, 181, 60))
        ax.set_xlabel("angle around the axis (degrees; 0: the outlet's side)")
        ax.set_ylabel("bin wall normal pressure $p_n$ (kPa)")
        ax.set_title(f"depth {filling.depth:.2f} m (z = {filling.z:.2f} m)", fontsize=10)
        ax.grid(alpha=0.3)
        labelled.update(zip(*reversed(ax.get_legend_handles_labels())))
    labelled["wall sliding speed (right axis)"] = plt.Line2D([], [], ls=":", color="0.4")
    key.legend(list(labelled.values()), list(labelled), loc="center", ncol=4, fontsize=8,
               frameon=False)
    g = check.geometry
    return save(fig, path, f"{check.scene.name}: the bin wall around the circumference, "
                           f"outlet offset {g.outlet_offset:g} m, against EN 1991-4")

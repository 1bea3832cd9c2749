"""The work-precision study's figures: error against run time per family, and each
measure's convergence against its knob with the fitted orders."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hopper_fenicsx.outputs.figures import pyplot, save


FAMILY_STYLE = {"h": ("tab:blue", "o", "mesh size, P2"), "P1": ("tab:cyan", "v", "mesh size, P1"),
                "dt": ("tab:orange", "s", "time step"),
                "bdf2": ("tab:purple", "P", "time step, BDF2"), "rtol": ("tab:green", "^", "rtol"),
                "mode": ("tab:red", "D", "frozen Jacobian")}
STUDY_MEASURES = (("segment_normal", "wall-segment normal force"),
                  ("profile", "wall-pressure profile"))
AWAY_MEASURES = (("segment_normal_away", "segment force, transition's segments out"),
                 ("profile_away", "profile, transition's segments out"))


def _measured(rows, family, measure, knob):
    members = sorted((r for r in rows if r["family"] == family and not r["reference"]
                      and r["completed"] and np.isfinite(r.get(measure, np.nan))
                      and r.get(measure, 0) > 0), key=lambda r: r[knob])
    return members


def plot_work_precision(path: Path, rows: list[dict]) -> Path:
    """Error against wall time, log-log: a curve per knob family, the base run (the
    scene's defaults) ringed; errors against each family's own reference."""
    plt = pyplot()
    measures = STUDY_MEASURES + tuple(m for m in AWAY_MEASURES
                                      if any(np.isfinite(r.get(m[0], np.nan)) for r in rows))
    fig, axes = plt.subplots(len(measures) // 2, 2, figsize=(11, 4.6 * (len(measures) // 2)),
                             squeeze=False)
    for ax, (measure, label) in zip(axes.ravel(), measures):
        for family, (colour, marker, name) in FAMILY_STYLE.items():
            members = _measured(rows, family, measure, "wall_s")
            if not members:
                continue
            ax.loglog([r["wall_s"] for r in members], [100 * r[measure] for r in members],
                      marker=marker, color=colour, label=name, lw=1)
        base = [r for r in rows if r["family"] in ("h", "dt") and not r["reference"]
                and r.get("base") == 1 and np.isfinite(r.get(measure, np.nan))]
        for r in base:
            ax.loglog(r["wall_s"], 100 * r[measure], "o", ms=14, mfc="none", mec="k", zorder=5)
        if base:
            ax.plot([], [], "o", ms=10, mfc="none", mec="k", label="the default")
        ax.set_xlabel("wall time of the run (s)")
        ax.set_ylabel(f"error, {label} (% of the largest)")
        ax.set_title(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    return save(fig, path, "Work against precision (each family against its finest run; both "
                "dt families against the BDF2 one's)")


def plot_convergence(path: Path, rows: list[dict], orders: dict) -> Path:
    """Error against mesh size and against dt, with the fitted slopes."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    panels = ((axes[0], ("h", "P1"), "mesh_size", "mesh size h (m)"),
              (axes[1], ("dt", "bdf2"), "dt", "time step dt (s)"))
    for ax, families, knob, xlabel in panels:
        for family in families:
            colour, _, name = FAMILY_STYLE[family]
            for (measure, label), marker in zip(STUDY_MEASURES, ("o", "s")):
                members = _measured(rows, family, measure, knob)
                if not members:
                    continue
                x = np.array([r[knob] for r in members])
                y = np.array([100 * r[measure] for r in members])
                ax.loglog(x, y, marker, color=colour, label=f"{label}, {name}")
                order = orders.get((family, measure), np.nan)
                if np.isfinite(order) and len(x) >= 2:
                    c = np.exp(np.mean(np.log(y) - order * np.log(x)))
                    xs = np.array([x.min(), x.max()])
                    ax.loglog(xs, c * xs ** order, "-" if marker == "o" else "--",
                              color=colour, lw=1)
                    ax.annotate(f"slope {order:.2f}", (xs[1], c * xs[1] ** order),
                                fontsize=7, color=colour, xytext=(4, 0),
                                textcoords="offset points")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("error (% of the largest)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return save(fig, path, "Observed convergence (against the finest run of each family)")

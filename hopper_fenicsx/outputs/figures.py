"""The paper's Figs. 3 and 4 (bin- and hopper-wall normal pressure over time) and the
discharge-rate history, with the closed-form references of DESIGN.md section 7.

    plot_discharge_figures(directory, wall_rows, history_rows, scene) -> [paths]

`wall_rows` are the wall stations of `wall_pressure.csv` (time, wall, x, y, s, p_n, ...;
p_n in Pa, compressive positive); `history_rows` the rows of `history.csv`. The curves are
the facet means `p_n_facet` (each wall facet's normal force over its length): the nodal
values of a P2 wall alternate between vertices and mid-sides by a mode with no resultant.
The walls are the boundaries with the bin wall's and the hopper wall's roles
(Scene.boundary_with_role), the references' dimensions Scene.silo_geometry's.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL
from hopper_fenicsx.silo import references
from hopper_fenicsx.silo.wall_measures import as_float as _float, wall_profile

DPI = 130
MAX_CURVES = 8


# --------------------------------------------------------------------------- data helpers
def select_times(times, limit: int = MAX_CURVES) -> list[float]:
    """At most `limit` of the sorted `times`, evenly spread, always the first and the last."""
    times = sorted(set(times))
    if len(times) <= limit:
        return times
    picks = np.unique(np.round(np.linspace(0, len(times) - 1, limit)).astype(int))
    return [times[i] for i in picks]


def _has_geometry(scene) -> bool:
    """Whether the mesh is a bin-hopper of known dimensions (Scene.silo_geometry): the
    [geometry] table's, or a polygon's that draws one; not a mesh file's or script's."""
    return scene.silo_geometry() is not None


def bin_reference_pressures(scene, y) -> dict[str, np.ndarray]:
    """Janssen p_h (Pa) on the bin wall at heights y: label -> array, for the scene's elastic
    K = nu/(1-nu) and for EN 1991-4's K = 1.1 (1 - sin phi)."""
    geometry, material = scene.silo_geometry(), scene.material
    depth = geometry.top_y - np.asarray(y, dtype=float)
    R, mu_w, g = geometry.hydraulic_radius, scene.wall_friction(BIN_WALL), scene.loading.gravity
    out = {}
    K = material.lateral_pressure_ratio
    out[fr"Janssen, elastic $K = \nu/(1-\nu)$ = {K:.3f}"] = references.janssen_pressure(
        depth, material.rho, g, R, mu_w, K)
    K = references.en1991_lateral_pressure_ratio(material.phi)
    out[fr"Janssen, EN 1991-4 $K = 1.1(1-\sin\phi)$ = {K:.3f}"] = references.janssen_pressure(
        depth, material.rho, g, R, mu_w, K)
    return out


def hopper_reference(scene, y) -> tuple[dict[str, np.ndarray], dict]:
    """EN 1991-4 section 6.3 hopper pressures (Pa) at heights y for the scene: label -> array,
    and the numbers behind them (h_h, p_vft, K, F_f, F_e)."""
    geometry, material = scene.silo_geometry(), scene.material
    mu_bin, mu_hop = scene.wall_friction(BIN_WALL), scene.wall_friction(HOPPER_WALL)
    K = material.lateral_pressure_ratio
    curves = references.hopper_reference_pressures(
        y, bin_width=geometry.bin_width, outlet_width=geometry.outlet_width,
        half_angle=geometry.half_angle, fill_height=geometry.fill_height, rho=material.rho,
        g=scene.loading.gravity, phi=material.phi, mu_w_bin=mu_bin, mu_w_hopper=mu_hop, K=K,
        S=geometry.hopper_shape_factor, hydraulic_radius=geometry.hydraulic_radius)
    info = {
        "h_h": references.hopper_apex_height(geometry.bin_width, geometry.outlet_width,
                                             geometry.half_angle),
        "p_vft": float(references.janssen_vertical_stress(
            geometry.fill_height, material.rho, scene.loading.gravity,
            geometry.hydraulic_radius, mu_bin, K)),
        "K": K,
        "F_f": (1.0 if mu_hop == 0
                else references.filling_hopper_factor(mu_hop, geometry.half_angle)),
        "F_e": references.discharge_hopper_factor(material.phi, mu_hop, geometry.half_angle),
    }
    labels = {
        "discharge": f"EN 1991-4 discharge, $F_e$ = {info['F_e']:.3f}",
        "filling": f"EN 1991-4 filling, $F_f$ = {info['F_f']:.3f}",
    }
    return {labels[k]: curves[k] for k in ("filling", "discharge")}, info


# --------------------------------------------------------------------------- plotting
def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, path: Path, title: str | None = None) -> Path:
    """Lay the figure out, write it and free it."""
    plt = pyplot()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _time_label(scene, t: float) -> str:
    label = f"t = {t:g} s"
    loading = getattr(scene, "loading", None)
    if loading is not None and hasattr(loading, "gravity_at"):
        g = loading.gravity_at(t)
        if g < loading.gravity * (1 - 1e-9):
            label += f" (g ramped to {g:.2f} m/s$^2$)"
    return label


def _clip_limits(values: np.ndarray, reference_values: np.ndarray) -> tuple[float, float]:
    """x limits (kPa) that show the wall's bulk and the references, not the corner peaks."""
    values = values[np.isfinite(values)]
    reference_values = reference_values[np.isfinite(reference_values)]
    if values.size == 0:
        values = np.zeros(1)
    q_lo, q_hi = np.percentile(values, [5, 95])
    span = max(q_hi - q_lo, abs(q_hi), abs(q_lo), 1e-9)
    # The bulk of the wall, widened by half its spread, but no wider than the data ...
    lo = max(min(q_lo - 0.5 * span, 0.0), min(values.min(), 0.0))
    hi = min(q_hi + 0.5 * span, values.max())
    # ... and always the whole of the reference curves.
    if reference_values.size:
        lo = min(lo, reference_values.min())
        hi = max(hi, reference_values.max())
    hi = max(hi, lo + 1e-9)
    pad = 0.05 * (hi - lo if hi > lo else 1.0)
    return lo - pad, hi + pad


def _pressure_figure(path: Path, rows: list[dict], wall: str, times: list[float], scene,
                     references_kpa: dict[str, tuple[np.ndarray, np.ndarray]], title: str,
                     notes: list[str], y_marks: list[tuple[str, float, str, str]]) -> Path:
    """p_n (kPa) against y of `wall` at `times`, with reference curves.

    The legend and the notes sit in a panel right of the plot, so that they never hide a
    curve.  y_marks: (label, y, "left"|"right", "above"|"below") dashed heights.
    """
    plt = pyplot()
    from matplotlib import cm

    fig, (ax, side) = plt.subplots(1, 2, figsize=(10.5, 6.0),
                                   gridspec_kw=dict(width_ratios=[1.6, 1.0]))
    side.axis("off")
    colours = cm.viridis(np.linspace(0.0, 0.85, len(times))) if len(times) > 1 else ["C0"]
    profiles, averaged = [], False
    # The two sides part at the outlet's centre (a mesh file's scene has no silo geometry).
    centre = getattr(scene.silo_geometry(), "outlet_offset", 0.0)
    for t, colour in zip(times, colours):
        y, p, both = wall_profile(rows, wall, t, centre=centre)
        averaged |= both
        profiles.append((t, y, p / 1e3, colour))
        ax.plot(p / 1e3, y, "-", marker=".", ms=4, lw=1.3, color=colour,
                label=_time_label(scene, t))
    styles = [("k", "-"), ("0.4", "--"), ("k", ":"), ("0.4", "-.")]
    ref_values = []
    for (label, (y, p)), (colour, style) in zip(references_kpa.items(), styles):
        ax.plot(p, y, style, color=colour, lw=1.7, label=label)
        ref_values.append(p)
    all_p = np.concatenate([p for _, _, p, _ in profiles]) if profiles else np.zeros(1)
    refs = np.concatenate(ref_values) if ref_values else np.zeros(0)
    lo, hi = _clip_limits(all_p, refs)
    ax.set_xlim(lo, hi)

    # Off-scale stations (the re-entrant bin-hopper corner is singular): a triangle on the
    # axis edge in the curve's colour; the extreme value goes into the notes.
    clipped = []
    for side_name, edge in (("high", hi), ("low", lo)):
        worst = None
        for t, y, p, colour in profiles:
            mask = p > hi if side_name == "high" else p < lo
            if mask.any():
                ax.plot(np.full(mask.sum(), edge), y[mask], ">" if side_name == "high" else "<",
                        color=colour, ms=8, mec="k", mew=0.5, clip_on=False, zorder=5)
                k = np.argmax(np.abs(p[mask]))
                if worst is None or abs(p[mask][k]) > abs(worst[0]):
                    worst = (p[mask][k], y[mask][k], t)
        if worst is not None:
            clipped.append(worst)

    for label, y_mark, where, vertical in y_marks:
        ax.axhline(y_mark, color="0.6", lw=0.8, ls=(0, (4, 3)), zorder=0)
        ax.annotate(label, xy=(0.01 if where == "left" else 0.99, y_mark),
                    xycoords=("axes fraction", "data"),
                    xytext=(0, 2 if vertical == "above" else -2), textcoords="offset points",
                    fontsize=7.5, color="0.3", ha="left" if where == "left" else "right",
                    va="bottom" if vertical == "above" else "top")
    ax.axvline(0.0, color="0.75", lw=0.8, zorder=0)
    ax.set_xlabel("normal wall pressure $p_n$ (kPa, compression positive)")
    ax.set_ylabel("height above the outlet y (m)")
    ax.grid(alpha=0.3)

    handles, labels = ax.get_legend_handles_labels()
    side.legend(handles, labels, loc="upper left", bbox_to_anchor=(0.0, 1.0), fontsize=8,
                frameon=True, title="time / reference", title_fontsize=8, borderaxespad=0.0)
    lines = ["Curves: facet means (each wall facet's normal force over",
             "  its length), " + ("the mean of the left and right walls." if averaged
                                  else "at the wall stations.")]
    lines += [""] + notes
    for value, y_at, t in clipped:
        lines += ["", "Triangles on the axis edge: stations off scale;",
                  f"  extreme $p_n$ = {value:.0f} kPa at y = {y_at:.3f} m (t = {t:g} s),",
                  "  at the singular re-entrant corner."]
    side.text(0.0, 0.0, "\n".join(lines), transform=side.transAxes, ha="left", va="bottom",
              fontsize=7.8, linespacing=1.45)
    fig.suptitle(title, fontsize=11)
    return save(fig, path)


def plot_bin_wall(path: Path, wall_rows: list[dict], scene, times=None) -> Path:
    """Fig. 3: bin-wall normal pressure against height at several times, with Janssen."""
    geometry, material, g = scene.silo_geometry(), scene.material, scene.loading.gravity
    wall = scene.boundary_with_role(BIN_WALL)
    if times is None:
        times = select_times([_float(r["time"]) for r in wall_rows if r["wall"] == wall])
    refs, marks = {}, []
    notes = ["No Janssen reference: the mesh is not the", "scene's bin-hopper geometry."]
    if _has_geometry(scene):
        y = np.linspace(geometry.transition_y, geometry.top_y, 200)
        refs = {k: (y, v / 1e3) for k, v in bin_reference_pressures(scene, y).items()}
        mu_w, R = scene.wall_friction(BIN_WALL), geometry.hydraulic_radius
        shape = "D/4 (round bin)" if geometry.axisymmetric else "B/2"
        notes = [f"Janssen at full gravity g = {g:g} m/s$^2$: hydraulic radius",
                 f"  R = {shape} = {R:g} m, $\\mu_w$ = {mu_w:g}, depth from the fill top",
                 f"  at y = {geometry.top_y:.3f} m, $\\rho$ = {material.rho:g} kg/m$^3$."]
        if mu_w > 0:
            notes.append(f"  Deep-fill limit $\\gamma R/\\mu_w$ = "
                         f"{material.rho * g * R / mu_w / 1e3:.2f} kPa (any K).")
        marks = [("top of fill", geometry.top_y, "left", "above"),
                 ("bin-hopper transition", geometry.transition_y, "right", "below")]
    return _pressure_figure(path, wall_rows, wall, times, scene, refs,
                            f"{scene.name}: bin-wall normal pressure $p_n$ against height "
                            "(Fig. 3)", notes, marks)


def plot_hopper_wall(path: Path, wall_rows: list[dict], scene, times=None) -> Path:
    """Fig. 4: hopper-wall normal pressure against height at several times, with EN 1991-4."""
    geometry, g = scene.silo_geometry(), scene.loading.gravity
    wall = scene.boundary_with_role(HOPPER_WALL)
    if times is None:
        times = select_times([_float(r["time"]) for r in wall_rows if r["wall"] == wall])
    refs, marks = {}, []
    notes = ["No EN 1991-4 reference: the mesh is not the", "scene's bin-hopper geometry."]
    if _has_geometry(scene):
        y = np.linspace(0.0, geometry.transition_y, 200)
        try:
            curves, info = hopper_reference(scene, y)
        except (ValueError, ZeroDivisionError) as err:
            notes = [f"No EN 1991-4 reference: {err}"]
        else:
            refs = {k: (y, v / 1e3) for k, v in curves.items()}
            shape = ("conical hopper (S = 2)" if geometry.axisymmetric
                     else "plane hopper (S = 1)")
            notes = [f"EN 1991-4 \u00a76.3, {shape}, full gravity g = {g:g} m/s$^2$:",
                     "  $p_n = F\\,p_v(x)$, x measured up from the virtual apex,",
                     f"  apex-to-transition height $h_h$ = {info['h_h']:.3f} m",
                     f"  ({info['h_h'] - geometry.transition_y:.3f} m below the outlet),",
                     f"  $p_{{vft}}$ = {info['p_vft'] / 1e3:.2f} kPa: Janssen vertical stress at",
                     f"  the transition with K = {info['K']:.3f}."]
        marks = [("bin-hopper transition", geometry.transition_y, "left", "above"),
                 ("outlet", 0.0, "right", "below")]
    return _pressure_figure(path, wall_rows, wall, times, scene, refs,
                            f"{scene.name}: hopper-wall normal pressure $p_n$ against height "
                            "(Fig. 4)", notes, marks)


def plot_discharge_rate(path: Path, history_rows: list[dict], scene) -> Path | None:
    """Discharge (outlet) and inflow (top) mass rates per metre of depth against time.

    Rows with converged == 0 (failed attempts) are skipped; returns None (no file) when the
    history has neither column.
    """
    columns = [c for c in ("discharge_rate", "inflow_rate")
               if any(c in r and np.isfinite(_float(r[c])) for r in history_rows)]
    if not columns:
        return None
    rows = [r for r in history_rows if _float(r.get("converged", 1)) != 0]
    skipped = len(history_rows) - len(rows)
    rows.sort(key=lambda r: _float(r["time"]))
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.4, 4.6))
    t = np.array([_float(r["time"]) for r in rows])
    styles = {"discharge_rate": ("C3", "o", "discharge through the outlet"),
              "inflow_rate": ("C0", "s", "inflow through the top")}
    for c in columns:
        colour, marker, label = styles[c]
        v = np.array([_float(r.get(c)) for r in rows])
        ax.plot(t, v, "-", marker=marker, ms=3.5, lw=1.4, color=colour, label=label)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("mass rate (kg/s of the whole silo)" if scene.geometry.axisymmetric
                  else "mass rate (kg/s per metre of depth)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if skipped:
        ax.annotate(f"{skipped} failed (non-converged) attempt(s) not shown", xy=(0.99, 0.02),
                    xycoords="axes fraction", ha="right", fontsize=7.5, color="0.35")
    ax.set_title(f"{scene.name}: discharge and inflow rates", fontsize=11)
    return save(fig, path)


def plot_discharge_figures(directory: Path, wall_rows: list[dict], history_rows: list[dict],
                           scene) -> list[Path]:
    """Write fig3_bin_wall.png, fig4_hopper_wall.png and (when the history has the rate
    columns) discharge_rate.png into `directory`; return the paths written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    # Figs. 3-4 are a section's profiles against its height y; a 3-D run's walls are in
    # wall_map.png (and a round silo's report, eccentric.png) instead.
    walls = set() if wall_rows and "z" in wall_rows[0] else {r["wall"] for r in wall_rows}
    if scene.boundary_with_role(BIN_WALL) in walls:
        paths.append(plot_bin_wall(directory / "fig3_bin_wall.png", wall_rows, scene))
    if scene.boundary_with_role(HOPPER_WALL) in walls:
        paths.append(plot_hopper_wall(directory / "fig4_hopper_wall.png", wall_rows, scene))
    rate = plot_discharge_rate(directory / "discharge_rate.png", history_rows, scene)
    if rate is not None:
        paths.append(rate)
    return paths


def planned_figures(scene, walls: list[str], gdim: int = 2) -> list[str]:
    """The figures a run of `scene` with these walls writes (write_run_figures)."""
    if not scene.output.figures:
        return []
    names = ["wall_pressure.png"] if walls else []
    if walls and gdim == 3:
        names.append("wall_map.png")
    if not scene.loading.quasi_static:
        names += [name for role, name in ((BIN_WALL, "fig3_bin_wall.png"),
                                          (HOPPER_WALL, "fig4_hopper_wall.png"))
                  if gdim == 2 and scene.boundary_with_role(role) in walls]
        names.append("discharge_rate.png")
    return names


def write_run_figures(directory: Path, wall_rows: list[dict], history_rows: list[dict],
                      scene) -> None:
    """figures/ of a run: wall_pressure.png (and a 3-D run's wall_map.png), and a dynamic
    scene's Figs. 3-4 and rates."""
    plot_wall_pressure(Path(directory) / "wall_pressure.png", wall_rows, scene)
    from hopper_fenicsx.outputs.wall_map import plot_wall_map
    plot_wall_map(Path(directory) / "wall_map.png", wall_rows, _walls_in_order(wall_rows, scene),
                  scene)
    if not scene.loading.quasi_static:
        plot_discharge_figures(directory, wall_rows, history_rows, scene)


def _walls_in_order(rows: list[dict], scene) -> list[str]:
    """The bin wall and the hopper wall first (by role, whatever their names), then the rest."""
    roles = (scene.boundary_with_role(role) for role in (BIN_WALL, HOPPER_WALL))
    walls = [w for w in roles if w and any(r["wall"] == w for r in rows)]
    return walls + sorted({r["wall"] for r in rows} - set(walls))


def plot_wall_pressure(path: Path, rows: list[dict], scene) -> None:
    """Normal pressure and wall shear against height on each wall; Janssen on the bin wall."""
    plt = pyplot()
    walls = _walls_in_order(rows, scene)
    if not walls:
        return
    times = sorted({r["time"] for r in rows})
    up = "z" if "z" in rows[0] else "y"  # the height: y in a plane section, z in 3-D
    fig, axes = plt.subplots(1, len(walls), figsize=(5.2 * len(walls), 5.5), squeeze=False)
    # A colour a time (eight output times in shades of one hue could not be told apart),
    # a marker a quantity: dots p_n, crosses tau.
    colours = plt.cm.viridis(np.linspace(0.0, 0.85, len(times)))
    for ax, wall in zip(axes[0], walls):
        ax.plot([], [], "k.", label="$p_n$")
        ax.plot([], [], "kx", ms=4, label=r"$\tau$")
        for t, colour in zip(times, colours):
            sel = [r for r in rows if r["wall"] == wall and r["time"] == t]
            sel.sort(key=lambda r: r[up])
            y = np.array([r[up] for r in sel])
            label = f"t = {t:g} s" if len(times) > 1 else None
            ax.plot(np.array([r["p_n_facet"] for r in sel]) / 1e3, y, ".", ms=3,
                    color=colour, label=label)
            ax.plot(np.array([r["tau_facet"] for r in sel]) / 1e3, y, "x", ms=3,
                    color=colour)
        spec = scene.boundaries.get(wall)
        geometry = scene.silo_geometry()
        if (scene.role_of(wall) == BIN_WALL and getattr(spec, "mu_w", 0) > 0
                and geometry is not None):
            material = scene.material
            y = np.linspace(geometry.transition_y, geometry.top_y, 100)
            K = material.lateral_pressure_ratio
            p = references.janssen_pressure(geometry.top_y - y, material.rho,
                                            scene.loading.gravity, geometry.hydraulic_radius,
                                            spec.mu_w, K)
            ax.plot(p / 1e3, y, "k-", lw=1.2, label=f"Janssen, K = {K:.3f}")
            ax.plot(spec.mu_w * p / 1e3, y, "k--", lw=1.0, label=r"Janssen $\mu_w p$")
        ax.set_title(wall.replace("_", " "))
        xlabel = "wall traction, facet means (kPa)"
        ax.set_ylabel(f"height {up} (m)")
        ax.grid(alpha=0.3)
        # The re-entrant bin-hopper corner carries a stress singularity: scale the axis to
        # the wall's bulk and note the clipped peak instead of letting it flatten the curve.
        # The note goes in the axis label, where no legend can cover it (one did, in the
        # hopper's lower right corner).
        values = np.array([r["p_n_facet"] for r in rows if r["wall"] == wall])
        high = max(np.percentile(values, 95), 1e-9)
        if values.max() > 1.5 * high:
            ax.set_xlim(-0.05 * high / 1e3, 1.5 * high / 1e3)
            xlabel += f"\ncorner peak {values.max() / 1e3:.0f} kPa, off scale"
        ax.set_xlabel(xlabel)
        ax.legend(fontsize=7, loc="best")  # after the limits: "best" of what is shown
    fig.suptitle(f"{scene.name}: wall pressures")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)

"""The default discharge's error budget (issue 27, item 1): what each candidate source
contributes to the 13% segment-force / 4.7% profile error of the work-precision study.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 nice -n 10 /usr/bin/python3 benchmarks/error_budget.py \
        [--cache /tmp/error_budget] [--runs VARIANT@H,...] [--table-only] [--no-fields] \
        [--figure docs/figures/error_budget_profiles.png]

Every run is the study's window (hopper_fenicsx/studies/work_precision.py, StudySpec(): the
discharge to t = 0.3, window means over the 0.04 s before t = 0.05, 0.1, 0.3), run in
process with ONE thing changed by a monkeypatch that applies to the preceding fill too (the
package is not edited):

    default        the scene as it is
    transport_off  StressConvection.apply -> identity (no upwind stress transport)
    jaumann_off    materials.history.jaumann_update -> identity (no Jaumann rotation)
    penalty_x10    k = penalty * E / h with penalty x 10 (fill and discharge)
    penalty_div10  the same, / 10
    gauss_facet    the wall integrals by Gauss (same degree 2k - 1) instead of GLL at the nodes
    dt_half        time.dt = 0.001 (backward Euler's share, for comparison with the dt family)
    graded         geometry.outlet_refinement = 0.35: the mesh refined towards the outlet and
                   the transition corners (size h * 0.35 there, h at half the bin width)
    graded_fine    the same with outlet_refinement = 0.2

Each run is cached under CACHE/runs/VARIANT-hH/ (wall_pressure.csv, history.csv, meta.json),
so the table is rebuilt without running again; the reference is `default` at h = 0.0175.
The measures are the study's (wall_measures.compare_profiles on the window means, the worse
wall, the worst of the three times), plus the same with a larger corner share left out
(CORNER 10%, 15%: the profile's RMS and ten equal segments of the wall's inner part), and the
per-segment breakdown at t = 0.3.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hopper_fenicsx import load_scene, run_scene  # noqa: E402
from hopper_fenicsx.outputs.io import read_csv  # noqa: E402
from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL  # noqa: E402
from hopper_fenicsx.silo.wall_measures import compare_profiles, on_grid, segment_forces  # noqa: E402
from hopper_fenicsx.studies.work_precision import StudySpec, discharged_mass, window_mean  # noqa: E402

SPEC = StudySpec()
REFERENCE = ("default", 0.0175)
PLAN = [("default", 0.05), ("default", 0.035), ("default", 0.025),
        ("transport_off", 0.05), ("transport_off", 0.035), ("transport_off", 0.025),
        ("jaumann_off", 0.05), ("jaumann_off", 0.025),
        ("penalty_x10", 0.05), ("penalty_x10", 0.025),
        ("penalty_div10", 0.05), ("penalty_div10", 0.025),
        ("gauss_facet", 0.05), ("gauss_facet", 0.025),
        ("dt_half", 0.05), ("dt_half", 0.025), ("graded", 0.05), ("graded", 0.035),
        ("graded", 0.025),
        ("graded_fine", 0.05)]
CORNERS = (0.05, 0.10, 0.15)


# ----------------------------------------------------------------------------- variants
@contextlib.contextmanager
def patched(obj, name, value):
    old = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield
    finally:
        setattr(obj, name, old)


@contextlib.contextmanager
def variant(name: str):
    """The monkeypatch of one variant (a no-op for `default` and the override variants)."""
    if name == "transport_off":
        from hopper_fenicsx.model.convection import StressConvection
        with patched(StressConvection, "apply",
                     lambda self, values: np.array(values, dtype=float, copy=True)):
            yield
    elif name == "jaumann_off":
        from hopper_fenicsx.materials import history
        with patched(history, "jaumann_update",
                     lambda stress, grad_v, dt: np.array(stress, dtype=float, copy=True)):
            yield
    elif name.startswith("penalty_"):
        from hopper_fenicsx.model import problem
        factor = {"penalty_x10": 10.0, "penalty_div10": 0.1}[name]
        original = problem.make_boundary

        def make_boundary(bname, spec, ctx, penalty, plan, stick_penalty=None):
            stick = None if stick_penalty is None else stick_penalty * factor
            return original(bname, spec, ctx, penalty * factor, plan, stick)
        with patched(problem, "make_boundary", make_boundary):
            yield
    elif name == "gauss_facet":
        from hopper_fenicsx.model import forms
        with patched(forms, "facet_quadrature_metadata",
                     lambda k, gdim=2, nodal=False: {"quadrature_degree": 2 * k - 1}):
            yield
    else:
        yield


def overrides(name: str, h: float, fields: bool) -> list[str]:
    times = "output.times=[" + ", ".join(f"{t:.12g}" for t in SPEC.sample_times()) + "]"
    out = [f"time.t_end={SPEC.t_end}", times, f"geometry.mesh_size={h}",
           f"output.xdmf={'true' if fields else 'false'}", "output.figures=false",
           "output.checkpoint_every=0"]
    if name == "dt_half":
        out.append("time.dt=0.001")
    if name == "graded":
        out.append("geometry.outlet_refinement=0.35")
    if name == "graded_fine":
        out.append("geometry.outlet_refinement=0.2")
    return out


def folder(cache: Path, name: str, h: float) -> Path:
    return cache / "runs" / f"{name}-h{h:g}"


def execute(cache: Path, name: str, h: float, fields: bool) -> None:
    """Run one variant on one mesh into the cache (skipped if it is there)."""
    from mpi4py import MPI
    directory = folder(cache, name, h)
    if (directory / "meta.json").exists():
        return
    scene = load_scene("discharge", overrides(name, h, fields and name == "default"))
    start = time.perf_counter()
    with variant(name):
        result = run_scene(scene, directory, MPI.COMM_SELF, quiet=True)
    wall_s = time.perf_counter() - start
    meta = {"variant": name, "h": h, "wall_s": wall_s, "dofs": int(result.summary["dofs"]),
            "steps": int(result.summary["steps"])}
    result.problem = None
    (directory / "meta.json").write_text(json.dumps(meta))
    print(f"error_budget: {name} h={h:g}: {wall_s:.0f} s, {meta['steps']} steps", flush=True)


# ----------------------------------------------------------------------------- measures
def load(cache: Path, name: str, h: float) -> dict | None:
    directory = folder(cache, name, h)
    if not (directory / "wall_pressure.csv").exists():
        return None
    rows = read_csv(directory / "wall_pressure.csv")
    meta_file = directory / "meta.json"
    meta = json.loads(meta_file.read_text()) if meta_file.exists() else {}
    if not meta and (directory / "wall_s.txt").exists():
        meta = {"wall_s": float((directory / "wall_s.txt").read_text())}
    return {"profiles": {t: window_mean(rows, t, SPEC) for t in SPEC.times},
            "discharged": discharged_mass(read_csv(directory / "history.csv")),
            "meta": meta}


def inner_measures(profile, reference, corner: float) -> dict:
    """profile RMS and worst of ten segment forces of the wall's inner part, the `corner`
    share next to each end left out (corner = 0: compare_profiles's segments)."""
    s_ref, p_ref, _ = reference
    p, _ = on_grid(profile, s_ref)
    length = s_ref[-1]
    inner = (s_ref >= corner * length - 1e-12) & (s_ref <= (1 - corner) * length + 1e-12)
    peak = max(float(np.max(np.abs(p_ref))), 1e-300)
    fa = segment_forces(s_ref[inner], p[inner])
    fb = segment_forces(s_ref[inner], p_ref[inner])
    return {"profile": float(np.sqrt(np.mean((p - p_ref)[inner] ** 2))) / peak,
            "segment": float(np.max(np.abs(fa - fb))) / max(float(np.max(np.abs(fb))), 1e-300),
            "per_segment": (np.abs(fa - fb) / max(float(np.max(np.abs(fb))), 1e-300)).tolist()}


def measure(run: dict, ref: dict) -> dict:
    """The study's measures (worse wall, worst time) and the corner-share variants."""
    out = {"seg": 0.0, "prof": 0.0}
    for corner in CORNERS:
        out[f"seg{corner:g}"] = 0.0
        out[f"prof{corner:g}"] = 0.0
    out["walls"] = {}
    for t, walls in ref["profiles"].items():
        for wall, reference in walls.items():
            value = compare_profiles(run["profiles"][t][wall], reference)
            out["seg"] = max(out["seg"], value["segment_normal"])
            out["prof"] = max(out["prof"], value["profile"])
            out[f"seg@{t:g}"] = max(out.get(f"seg@{t:g}", 0.0), value["segment_normal"])
            out[f"prof@{t:g}"] = max(out.get(f"prof@{t:g}", 0.0), value["profile"])
            for corner in CORNERS:
                inner = inner_measures(run["profiles"][t][wall], reference,
                                       0.0 if corner == 0 else corner)
                out[f"seg{corner:g}"] = max(out[f"seg{corner:g}"], inner["segment"])
                out[f"prof{corner:g}"] = max(out[f"prof{corner:g}"], inner["profile"])
            if t == SPEC.times[-1]:
                out["walls"][wall] = {"seg": value["segment_normal"], "prof": value["profile"],
                                      "corner": value["corner"],
                                      "per_segment": inner_measures(run["profiles"][t][wall],
                                                                    reference, 0.0)["per_segment"]}
    out["discharge"] = abs(run["discharged"] - ref["discharged"]) / abs(ref["discharged"])
    return out


def pct(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    return f"{100 * x:.2g}%" if 100 * x < 10 else f"{100 * x:.0f}%"


def table(cache: Path, plan) -> str:
    ref = load(cache, *REFERENCE)
    if ref is None:
        return "no reference run in the cache"
    lines = ["| variant | h | wall s | vs ref: seg / prof (t=0.05, 0.1, 0.3 seg) | "
             "vs ref seg, corner 10% / 15% | vs ref prof, corner 10% / 15% | discharged | "
             "vs same-h default: seg / prof | seg@0.3 / prof@0.3 |",
             "|---|---|---|---|---|---|---|---|---|"]
    segments = []
    for name, h in [*plan, REFERENCE]:
        run = load(cache, name, h)
        if run is None:
            continue
        m = measure(run, ref)
        base = load(cache, "default", h)
        s = measure(run, base) if base is not None and name != "default" else None
        sens = f"{pct(s['seg'])} / {pct(s['prof'])}" if s else "-"
        sens3 = f"{pct(s['seg@0.3'])} / {pct(s['prof@0.3'])}" if s else "-"
        lines.append(
            f"| {name} | {h:g} | {run['meta'].get('wall_s', math.nan):.0f} | "
            f"{pct(m['seg'])} / {pct(m['prof'])} ({pct(m['seg@0.05'])}, {pct(m['seg@0.1'])}, "
            f"{pct(m['seg@0.3'])}) | {pct(m['seg0.1'])} / {pct(m['seg0.15'])} | "
            f"{pct(m['prof0.1'])} / {pct(m['prof0.15'])} | {pct(m['discharge'])} | {sens} | "
            f"{sens3} |")
        if name == "default" or (s is not None):
            for wall, w in m["walls"].items():
                segments.append(f"| {name} vs ref | {h:g} | {wall} | {pct(w['seg'])} | "
                                f"{pct(w['prof'])} | {pct(w['corner'])} | "
                                + " ".join(pct(x) for x in w["per_segment"]) + " |")
            if s is not None:
                for wall, w in s["walls"].items():
                    segments.append(f"| {name} vs default | {h:g} | {wall} | {pct(w['seg'])} | "
                                    f"{pct(w['prof'])} | {pct(w['corner'])} | "
                                    + " ".join(pct(x) for x in w["per_segment"]) + " |")
    lines += ["", "Per wall at t = 0.3 (window mean): segment error, profile, corner RMS, and "
              "each of the ten segments' |dF| / max|F_ref| (segment 1 at s = 0: the top of "
              "the bin wall, the transition on the hopper wall).", "",
              "| run | h | wall | seg | prof | corner | segments 1..10 |",
              "|---|---|---|---|---|---|---|",
              *segments]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- fields
def read_fields(directory: Path, time_value: float) -> dict:
    """The XDMF fields of a run at `time_value`: vertex coordinates, cells, cell centroids
    and areas, velocity at the vertices, mean pressure and equivalent plastic strain per cell."""
    import h5py
    with h5py.File(directory / "fields" / "fields.h5", "r") as f:
        x = f["Mesh/mesh/geometry"][:, :2]
        cells = f["Mesh/mesh/topology"][:]
        key = min(f["Function/velocity"].keys(),
                  key=lambda k: abs(float(k.replace("_", ".")) - time_value))
        out = {"x": x, "cells": cells, "time": float(key.replace("_", "."))}
        out["velocity"] = f[f"Function/velocity/{key}"][:, :2]
        for name in ("mean_pressure", "equivalent_plastic_strain"):
            out[name] = f[f"Function/{name}/{key}"][:, 0]
    a, b, c = (x[cells[:, k]] for k in range(3))
    out["centroid"] = (a + b + c) / 3
    out["area"] = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                               - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))
    return out


def regions(points: np.ndarray) -> dict:
    """Masks of the default silo's regions: within 0.1 m of the transition corners
    (x = +-B/2 at the transition) or of the outlet's edges (x = +-b/2, y = 0), the rest of
    the hopper (below the transition), the bin; the dimensions are the scene's."""
    geometry = load_scene("discharge").silo_geometry()
    y_t = geometry.transition_y
    half_b, half_w = 0.5 * geometry.bin_width, 0.5 * geometry.outlet_width
    d_t = np.minimum(np.hypot(points[:, 0] - half_b, points[:, 1] - y_t),
                     np.hypot(points[:, 0] + half_b, points[:, 1] - y_t))
    d_o = np.minimum(np.hypot(points[:, 0] - half_w, points[:, 1]),
                     np.hypot(points[:, 0] + half_w, points[:, 1]))
    transition, outlet = d_t < 0.1, d_o < 0.1
    rest = ~(transition | outlet)
    return {"transition corners (0.1 m)": transition, "outlet edges (0.1 m)": outlet,
            "hopper, the rest": rest & (points[:, 1] < y_t),
            "bin, the rest": rest & (points[:, 1] >= y_t)}


def compare_fields(cache: Path, h_values, time_value: float = 0.3) -> str:
    """Where the default runs' fields differ from the reference's at `time_value`: per
    region, the area-weighted RMS of |v - v_ref| / max|v_ref| and of the mean pressure's
    difference / max|p_ref|, and the region's share of the squared difference (the coarse
    runs' fields interpolated onto the reference's cell centroids)."""
    from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
    ref = read_fields(folder(cache, *REFERENCE), time_value)
    pts, area = ref["centroid"], ref["area"]
    v_ref = LinearNDInterpolator(ref["x"], ref["velocity"])(pts)
    masks = regions(pts)
    v_peak = float(np.max(np.linalg.norm(v_ref, axis=1)))
    p_peak = float(np.max(np.abs(ref["mean_pressure"])))
    lines = ["| h | region | area share | RMS dv / max v_ref | share of sum dv^2 | "
             "RMS dp / max p_ref | share of sum dp^2 | eps_p RMS diff / max |",
             "|---|---|---|---|---|---|---|---|"]
    for h in h_values:
        directory = folder(cache, "default", h)
        if not (directory / "fields" / "fields.h5").exists():
            continue
        run = read_fields(directory, time_value)
        v = LinearNDInterpolator(run["x"], run["velocity"])(pts)
        p = NearestNDInterpolator(run["centroid"], run["mean_pressure"])(pts)
        e = NearestNDInterpolator(run["centroid"], run["equivalent_plastic_strain"])(pts)
        dv2 = np.nan_to_num(np.sum((v - v_ref) ** 2, axis=1))
        dp2 = (p - ref["mean_pressure"]) ** 2
        de2 = (e - ref["equivalent_plastic_strain"]) ** 2
        e_peak = max(float(np.max(np.abs(ref["equivalent_plastic_strain"]))), 1e-300)
        total_v, total_p = np.sum(dv2 * area), np.sum(dp2 * area)
        for name, m in masks.items():
            a = np.sum(area[m])
            lines.append(
                f"| {h:g} | {name} | {pct(a / area.sum())} | "
                f"{pct(math.sqrt(np.sum(dv2[m] * area[m]) / a) / v_peak)} | "
                f"{pct(np.sum(dv2[m] * area[m]) / total_v)} | "
                f"{pct(math.sqrt(np.sum(dp2[m] * area[m]) / a) / p_peak)} | "
                f"{pct(np.sum(dp2[m] * area[m]) / total_p)} | "
                f"{pct(math.sqrt(np.sum(de2[m] * area[m]) / a) / e_peak)} |")
    return "\n".join(lines)


def plot_profiles(cache: Path, path: Path, runs) -> None:
    """The window-mean p_n at t = 0.3 along both walls, for `runs` [(variant, h)], with a
    zoom on the transition (the bin wall's lower end, the hopper wall's upper end)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    t = SPEC.times[-1]
    scene = load_scene("discharge")  # the walls by role
    for name, h in runs:
        run = load(cache, name, h)
        if run is None:
            continue
        walls = run["profiles"][t]
        bin_s, bin_p, _ = walls[scene.boundary_with_role(BIN_WALL)]
        hop_s, hop_p, _ = walls[scene.boundary_with_role(HOPPER_WALL)]
        # One arc length from the top of the bin wall down the hopper wall to the outlet.
        s = np.concatenate([bin_s, bin_s[-1] + hop_s])
        p = np.concatenate([bin_p, hop_p]) / 1e3
        label = f"{name}, h {h:g}"
        for ax in axes:
            ax.plot(s, p, lw=1.2 if (name, h) != REFERENCE else 2.0, label=label)
        length = bin_s[-1]
    axes[0].set_xlabel("s from the bin's top, down the bin wall then the hopper wall (m)")
    axes[1].set_xlim(length - 0.3, length + 0.3)
    axes[1].set_xlabel("s (m), near the transition (dotted)")
    for ax in axes:
        ax.axvline(length, color="k", ls=":", lw=0.8)
        ax.set_ylabel("window-mean p_n at t = 0.3 s (kPa)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_field_difference(cache: Path, path: Path, h: float = 0.05,
                          time_value: float = 0.3) -> None:
    """Maps on the reference mesh at t = 0.3: the reference's equivalent plastic strain
    (where the shear zones are), and the default h run's differences from it: mean
    pressure (/ max |p_ref|), |v - v_ref| (/ max |v_ref|), equivalent plastic strain."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation
    from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
    ref = read_fields(folder(cache, *REFERENCE), time_value)
    run = read_fields(folder(cache, "default", h), time_value)
    pts = ref["centroid"]
    tri = Triangulation(ref["x"][:, 0], ref["x"][:, 1], ref["cells"])
    p_peak = float(np.max(np.abs(ref["mean_pressure"])))
    v_ref = LinearNDInterpolator(ref["x"], ref["velocity"])(pts)
    v = LinearNDInterpolator(run["x"], run["velocity"])(pts)
    eps = NearestNDInterpolator(run["centroid"], run["equivalent_plastic_strain"])(pts)
    p = NearestNDInterpolator(run["centroid"], run["mean_pressure"])(pts)
    panels = [("reference eps_p (h 0.0175)", ref["equivalent_plastic_strain"], "viridis", None),
              (f"eps_p: h {h:g} - reference", eps - ref["equivalent_plastic_strain"], "RdBu_r",
               "sym"),
              (f"mean pressure: (h {h:g} - ref) / max|p_ref|",
               (p - ref["mean_pressure"]) / p_peak, "RdBu_r", "sym"),
              (f"|v - v_ref| / max|v_ref| (h {h:g})",
               np.nan_to_num(np.linalg.norm(v - v_ref, axis=1))
               / float(np.nanmax(np.linalg.norm(v_ref, axis=1))), "magma", None)]
    fig, axes = plt.subplots(1, 4, figsize=(15, 5.5))
    for ax, (title, values, cmap, sym) in zip(axes, panels):
        kw = {}
        if sym:
            lim = float(np.percentile(np.abs(values), 99.5))
            kw = {"vmin": -lim, "vmax": lim}
        art = ax.tripcolor(tri, facecolors=values, cmap=cmap, **kw)
        ax.set_aspect("equal")
        ax.set_ylim(-0.05, 1.6)
        ax.set_title(title, fontsize=9)
        fig.colorbar(art, ax=ax, shrink=0.7)
    fig.suptitle(f"t = {time_value:g} s (instantaneous), the lower part of the silo")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def summary(cache: Path, plan) -> str:
    """One row per variant: its sensitivity (against the same mesh's default run:
    segment forces / profiles, the study's worst-time measures) at each mesh, and the slope
    log(sensitivity) / log(h) between the coarsest and finest meshes it ran on."""
    names = list(dict.fromkeys(name for name, _ in plan if name != "default"))
    meshes = sorted({h for _, h in plan}, reverse=True)
    lines = ["| variant | " + " | ".join(f"h {h:g}: seg / prof" for h in meshes)
             + " | slope seg / prof |", "|---|" + "---|" * (len(meshes) + 1)]
    for name in names:
        cells, found = [], []
        for h in meshes:
            run, base = load(cache, name, h), load(cache, "default", h)
            if run is None or base is None:
                cells.append("-")
                continue
            m = measure(run, base)
            cells.append(f"{pct(m['seg'])} / {pct(m['prof'])}")
            found.append((h, m["seg"], m["prof"]))
        slope = "-"
        if len(found) >= 2:
            (h1, s1, p1), (h2, s2, p2) = found[0], found[-1]
            r = math.log(h1 / h2)
            slope = f"{math.log(s1 / s2) / r:.2f} / {math.log(p1 / p2) / r:.2f}"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {slope} |")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("/tmp/error_budget"))
    parser.add_argument("--runs", default="", help="VARIANT@H,... (default: the whole plan)")
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("--no-fields", dest="fields", action="store_false",
                        help="no XDMF fields for the default runs (for the field comparison)")
    parser.add_argument("--figure", type=Path, default=None,
                        help="write the default runs' t = 0.3 wall profiles to this PNG")
    args = parser.parse_args(argv)
    plan = PLAN
    if args.runs:
        plan = [(r.split("@")[0], float(r.split("@")[1])) for r in args.runs.split(",")]
    if not args.table_only:
        for name, h in [REFERENCE, *sorted(plan, key=lambda r: -r[1])]:  # cheap first
            try:
                execute(args.cache, name, h, args.fields)
            except Exception as err:  # noqa: BLE001 -- one failed variant, not the table
                print(f"error_budget: {name} h={h:g} failed: {err!r}", flush=True)
    shown = PLAN if args.table_only and not args.runs else plan
    text = ("Sensitivities (each variant against the same mesh's default run):\n\n"
            + summary(args.cache, shown) + "\n\nAgainst the reference (default, h 0.0175) "
            "and the same mesh's default:\n\n" + table(args.cache, shown))
    if (folder(args.cache, *REFERENCE) / "fields" / "fields.h5").exists():
        text += ("\n\nThe default runs' fields against the reference's at t = 0.3 (instantaneous)"
                 ", by region:\n\n" + compare_fields(args.cache, (0.05, 0.035, 0.025)))
    if args.figure:
        plot_profiles(args.cache, args.figure, [("default", h) for h in (0.05, 0.035, 0.025)]
                      + [("graded", 0.05), REFERENCE])
        plot_field_difference(args.cache, args.figure.with_name(args.figure.stem + "_fields.png"))
    print(text)
    (args.cache / "table.md").write_text(text + "\n")


if __name__ == "__main__":
    main()

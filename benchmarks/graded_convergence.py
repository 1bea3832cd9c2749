"""What mesh grading buys, against a graded reference (issue 27, item 2, the spatial half).

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 nice -n 10 /usr/bin/python3 \
        benchmarks/graded_convergence.py [--cache /tmp/graded_convergence] \
        [--runs NAME@H@DT,...] [--table-only] [--figure docs/figures/graded_convergence.png]

Every run is the study's window (StudySpec(): the discharge to t = 0.3, window means over
the 0.04 s before t = 0.05, 0.1, 0.3), in process and serial, with the scene's overrides
only (the package is not edited):

    graded   geometry.outlet_refinement = 0.35 (the mesh refined to h x 0.35 towards the
             outlet and the bin-hopper transition corners)
    default  the uniform mesh (for comparison; the work-precision study's runs)

A run is NAME at mesh size H and time step DT. It is cached under CACHE/runs/ with the
folder names of benchmarks/error_budget.py (`graded-hH`, `default-hH` at dt 0.002,
`dt_half-hH` for the uniform mesh at dt 0.001), and `graded_dtDT-hH` for a graded mesh at
another dt, so the error budget's runs can be copied in and are not run again.

The measures (each on the window means, the worse wall and the worst of the three times,
as the study does):

    seg        the worst of the ten segment forces (compare_profiles, segment_normal)
    prof       the RMS of p_n without 5% of the wall at each end (compare_profiles, profile)
    seg_away   the same ten segments without the two that touch the transition corner
               (the bin wall's segment at the transition and the hopper wall's), still
               relative to the wall's largest reference segment force
    seg_corner those two segments on their own
    seg_away2, seg_corner2, prof_away2  the same with two segments each side of the
               transition left out, or on their own (the bin wall's last two, 0.4 m, and the
               hopper wall's first two, 0.16 m: where the error budget found the error)
    seg_away3, prof_away3  the same without three segments each side (0.6 m of the bin wall,
               0.24 m of the hopper wall)
    prof_away  prof, also without 0.1 m of each wall next to the transition
    prof_corner the RMS of p_n over those 0.1 m

The walls are found by role (BIN_WALL, HOPPER_WALL) and the transition's end of each wall
from the stations' coordinates (the end nearest the transition corner).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from hopper_fenicsx import load_scene, run_scene  # noqa: E402
from hopper_fenicsx.outputs.io import read_csv  # noqa: E402
from hopper_fenicsx.silo.wall_measures import (CORNER, compare_profiles, on_grid,  # noqa: E402
                                               segment_forces)
from hopper_fenicsx.studies.work_precision import discharged_mass, window_mean  # noqa: E402

import error_budget as eb  # noqa: E402  (the study's window, its overrides, its folders)

SPEC = eb.SPEC
DT = 0.002  # the scene's dt
REFINEMENT = 0.35
TRANSITION_BAND = 0.1  # m of each wall next to the transition left out of prof_away
COARSE = (0.05, 0.035, 0.025)
REFERENCE = ("graded", 0.0175, DT)
REFERENCE_DT = ("graded", 0.0175, 0.001)
REFERENCE_DT2 = ("graded", 0.0175, 0.0005)
FINEST = ("graded", 0.0125, 0.001)  # one level finer than the reference, at dt 0.001
DTS = (0.002, 0.001, 0.0005)
UNIFORM_REFERENCE = ("default", 0.0175, DT)
DT_MESH = 0.025
PLAN = [("graded", h, DT) for h in COARSE] + [REFERENCE,
        ("graded", DT_MESH, 0.001), ("graded", DT_MESH, 0.0005),
        REFERENCE_DT, ("graded", 0.05, 0.001), ("graded", 0.035, 0.001),
        ("graded", 0.05, 0.0005), ("graded", 0.035, 0.0005), REFERENCE_DT2,
        ("graded", 0.0125, 0.001)]


def folder(cache: Path, name: str, h: float, dt: float) -> Path:
    if dt == DT:
        return cache / "runs" / f"{name}-h{h:g}"
    if name == "default" and dt == 0.001:
        return cache / "runs" / f"dt_half-h{h:g}"
    return cache / "runs" / f"{name}_dt{dt:g}-h{h:g}"


def overrides(name: str, h: float, dt: float) -> list[str]:
    out = eb.overrides("graded" if name == "graded" else "default", h, False)
    if dt != DT:
        out.append(f"time.dt={dt:g}")
    return out


def execute(cache: Path, name: str, h: float, dt: float) -> None:
    """Run one configuration into the cache (skipped if it is there)."""
    from mpi4py import MPI
    directory = folder(cache, name, h, dt)
    if (directory / "meta.json").exists():
        return
    scene = load_scene("discharge", overrides(name, h, dt))
    load_before = os.getloadavg()
    start, start_utc = time.perf_counter(), time.strftime("%H:%M:%S", time.gmtime())
    result = run_scene(scene, directory, MPI.COMM_SELF, quiet=True)
    wall_s = time.perf_counter() - start
    meta = {"variant": name, "h": h, "dt": dt, "wall_s": wall_s,
            "dofs": int(result.summary["dofs"]), "steps": int(result.summary["steps"]),
            "start_utc": start_utc, "end_utc": time.strftime("%H:%M:%S", time.gmtime()),
            "load_before": load_before[0], "load_after": os.getloadavg()[0]}
    result.problem = None
    (directory / "meta.json").write_text(json.dumps(meta))
    print(f"graded_convergence: {name} h={h:g} dt={dt:g}: {wall_s:.0f} s, "
          f"{meta['dofs']} dofs, load {meta['load_before']:.1f} -> {meta['load_after']:.1f}",
          flush=True)


# ----------------------------------------------------------------------------- measures
def transition_ends(directory: Path) -> dict:
    """Per wall name: True if the wall's transition end is at s = 0, False if at its far
    end (from the stations at t = 0: the end whose station is nearer the corner)."""
    geometry = load_scene("discharge").silo_geometry()
    corner = np.array([0.5 * geometry.bin_width, geometry.transition_y])
    out = {}
    rows = [r for r in read_csv(directory / "wall_pressure.csv") if abs(r["time"]) < 1e-12]
    for wall in {r["wall"] for r in rows}:
        side = [r for r in rows if r["wall"] == wall and r["x"] > 0]
        first, last = min(side, key=lambda r: r["s"]), max(side, key=lambda r: r["s"])
        d = [math.hypot(r["x"] - corner[0], r["y"] - corner[1]) for r in (first, last)]
        out[wall] = d[0] < d[1]
    return out


_LOADED: dict = {}


def load(cache: Path, name: str, h: float, dt: float) -> dict | None:
    key = (str(cache), name, h, dt)
    if key not in _LOADED:
        _LOADED[key] = _load(cache, name, h, dt)
    return _LOADED[key]


def _load(cache: Path, name: str, h: float, dt: float) -> dict | None:
    directory = folder(cache, name, h, dt)
    if not (directory / "wall_pressure.csv").exists():
        return None
    rows = read_csv(directory / "wall_pressure.csv")
    meta_file = directory / "meta.json"
    meta = json.loads(meta_file.read_text()) if meta_file.exists() else {}
    if "dofs" not in meta and (directory / "summary.json").exists():
        meta["dofs"] = json.loads((directory / "summary.json").read_text()).get("dofs")
    return {"profiles": {t: window_mean(rows, t, SPEC) for t in SPEC.times},
            "discharged": discharged_mass(read_csv(directory / "history.csv")),
            "meta": meta, "ends": transition_ends(directory)}


def wall_measures(profile, reference, at_start: bool) -> dict:
    """One wall's measures against the reference profile; `at_start`: the transition is at
    s = 0 of this wall (else at its end)."""
    s_ref, p_ref, _ = reference
    p, _ = on_grid(profile, s_ref)
    length = s_ref[-1]
    peak = max(float(np.max(np.abs(p_ref))), 1e-300)
    fa, fb = segment_forces(s_ref, p), segment_forces(s_ref, p_ref)
    per = np.abs(fa - fb) / max(float(np.max(np.abs(fb))), 1e-300)
    k = 0 if at_start else len(per) - 1
    away = np.delete(per, k)
    two = [0, 1] if at_start else [len(per) - 2, len(per) - 1]
    away2 = np.delete(per, two)
    three = [0, 1, 2] if at_start else [len(per) - 3, len(per) - 2, len(per) - 1]
    away3 = np.delete(per, three)
    inner = (s_ref >= CORNER * length) & (s_ref <= (1 - CORNER) * length)
    d_t = s_ref if at_start else length - s_ref  # distance along the wall to the transition
    band = d_t < TRANSITION_BAND
    band2 = d_t < 2 * length / len(per) - 1e-12  # the two segments next to the transition
    band3 = d_t < 3 * length / len(per) - 1e-12
    rms = lambda m: float(np.sqrt(np.mean((p - p_ref)[m] ** 2))) / peak  # noqa: E731
    return {"seg_away": float(np.max(away)), "seg_corner": float(per[k]),
            "seg_away2": float(np.max(away2)), "seg_corner2": float(np.max(per[two])),
            "prof_away2": rms(inner & ~band2),
            "seg_away3": float(np.max(away3)), "prof_away3": rms(inner & ~band3),
            "prof_away": rms(inner & ~band), "prof_corner": rms(band),
            "per_segment": per.tolist()}


KEYS = ("seg", "prof", "seg_away", "prof_away", "seg_corner", "prof_corner", "seg_away2",
        "prof_away2", "seg_corner2", "seg_away3", "prof_away3")


def measure(run: dict, ref: dict) -> dict:
    """Every measure, the worse wall and the worst of the three times; `@t` per time."""
    out = {k: 0.0 for k in KEYS}
    out["walls"] = {}
    for t, walls in ref["profiles"].items():
        for wall, reference in walls.items():
            study = compare_profiles(run["profiles"][t][wall], reference)
            local = wall_measures(run["profiles"][t][wall], reference, ref["ends"][wall])
            values = {"seg": study["segment_normal"], "prof": study["profile"], **local}
            for key in KEYS:
                out[key] = max(out[key], values[key])
                out[f"{key}@{t:g}"] = max(out.get(f"{key}@{t:g}", 0.0), values[key])
            if t == SPEC.times[-1]:
                out["walls"][wall] = values
    out["discharge"] = abs(run["discharged"] - ref["discharged"]) / abs(ref["discharged"])
    return out


def pct(x: float) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{100 * x:.2g}%" if 100 * x < 10 else f"{100 * x:.0f}%"


def slope(hs, errors) -> float:
    """The least-squares slope of log(error) against log(h)."""
    if len(hs) < 2 or min(errors) <= 0:
        return math.nan
    return float(np.polyfit(np.log(hs), np.log(errors), 1)[0])


def richardson(hs, d12: float, d23: float) -> float:
    """The observed order p from successive differences d12 = |f1 - f2|, d23 = |f2 - f3| of
    three levels h1 > h2 > h3: (h1^p - h2^p) / (h2^p - h3^p) = d12 / d23 (NaN unless the
    differences shrink)."""
    if not (d12 > d23 > 0):
        return math.nan
    h1, h2, h3 = hs
    ratio = lambda p: (h1 ** p - h2 ** p) / (h2 ** p - h3 ** p)  # noqa: E731
    lo, hi = 1e-3, 12.0
    if not ratio(lo) < d12 / d23 < ratio(hi):
        return math.nan
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ratio(mid) < d12 / d23 else (lo, mid)
    return 0.5 * (lo + hi)


def row(label: str, m: dict) -> str:
    return (f"| {label} | {pct(m['seg'])} / {pct(m['prof'])} | "
            f"{pct(m['seg_away'])} / {pct(m['prof_away'])} | "
            f"{pct(m['seg_corner'])} / {pct(m['prof_corner'])} | "
            f"{pct(m['seg_away2'])} / {pct(m['prof_away2'])} / {pct(m['seg_corner2'])} | "
            f"{pct(m['seg_away3'])} / {pct(m['prof_away3'])} | "
            f"{pct(m['seg@0.05'])}, {pct(m['seg@0.1'])}, {pct(m['seg@0.3'])} | "
            f"{pct(m['seg_away@0.05'])}, {pct(m['seg_away@0.1'])}, {pct(m['seg_away@0.3'])} | "
            f"{pct(m['discharge'])} |")


HEAD = ("| run | seg / prof | away from the transition: seg / prof | the transition's two "
        "segments / its 0.1 m: seg / prof | two segments each side: seg / prof without them, "
        "seg of those four | three segments each side left out: seg / prof | seg at t = 0.05, 0.1, 0.3 | seg away at t = 0.05, 0.1, 0.3 | discharged "
        "mass |\n|---|---|---|---|---|---|---|---|---|")


def cost_table(cache: Path, plan) -> str:
    lines = ["| run | h | dt | dofs | steps | wall s (serial) | started (UTC) | load avg "
             "before -> after |", "|---|---|---|---|---|---|---|---|"]
    for name, h, dt in plan:
        run = load(cache, name, h, dt)
        if run is None:
            if name == "graded":
                lines.append(f"| {name} | {h:g} | {dt:g} | - | - | not run | - | - |")
            continue
        m = run["meta"]
        load_text = (f"{m['load_before']:.1f} -> {m['load_after']:.1f}" if "load_before" in m
                     else "(not recorded)")
        lines.append(f"| {name} | {h:g} | {dt:g} | {m.get('dofs', '-')} | {m.get('steps', '-')} "
                     f"| {m.get('wall_s', math.nan):.0f} | {m.get('start_utc', '-')} | "
                     f"{load_text} |")
    return "\n".join(lines)


def family_orders(runs: list, ref: dict | None, label: str) -> list[str]:
    """Slopes against `ref` and Richardson orders from successive differences, for three
    levels `runs` [(step, run)] from coarse to fine."""
    steps = [x for x, _ in runs]
    out = []
    if len(runs) < 3:
        return [f"| {label} | (fewer than three levels) | | |"]
    diffs = [measure(runs[1][1], runs[0][1]), measure(runs[2][1], runs[1][1])]
    for key in KEYS:
        pairs = [(x, measure(r, ref)[key]) for x, r in runs if r is not ref]
        against = (slope([x for x, _ in pairs], [e for _, e in pairs])
                   if ref is not None else math.nan)
        d12, d23 = diffs[0][key], diffs[1][key]
        p = richardson(steps, d12, d23)
        out.append(f"| {label} | {key} | {against:.2f} | {pct(d12)}, {pct(d23)} | "
                   + ("not monotone" if not math.isfinite(p) else f"{p:.2f}") + " |")
    return out


def spatial_table(cache: Path, ref_key, dt: float, title: str) -> str | None:
    """The graded and uniform families at time step dt against the reference ref_key."""
    ref = load(cache, *ref_key)
    if ref is None:
        return None
    lines = [f"Against {title}:", "", HEAD]
    for name in ("graded", "default"):
        for h in (*COARSE, 0.0175, 0.0125):
            run = load(cache, name, h, dt)
            if run is not None and (name, h, dt) != tuple(ref_key):
                lines.append(row(f"{'graded' if name == 'graded' else 'uniform'} h {h:g}, "
                                 f"dt {dt:g}", measure(run, ref)))
    return "\n".join(lines)


def report(cache: Path) -> str:
    ref = load(cache, *REFERENCE)
    ref_fine = load(cache, *REFERENCE_DT)
    parts = []
    if ref is None:
        parts.append("no graded reference (graded h 0.0175) in the cache yet")
    # 1. the spatial families against a reference at the same dt.
    for ref_key, dt, title in (
            (REFERENCE, DT, "the graded reference (graded h 0.0175, dt 0.002)"),
            (REFERENCE_DT, 0.001, "the graded reference at dt 0.001 (graded h 0.0175, dt "
                                  "0.001), every run at dt 0.001"),
            (REFERENCE_DT2, 0.0005, "the graded reference at dt 0.0005 (graded h 0.0175, dt "
                                    "0.0005), every run at dt 0.0005"),
            (FINEST, 0.001, "graded h 0.0125 at dt 0.001 (one level finer than the "
                            "reference), every run at dt 0.001"),
            (UNIFORM_REFERENCE, DT, "the study's uniform reference (uniform h 0.0175, dt "
                                    "0.002)")):
        text = spatial_table(cache, ref_key, dt, title)
        if text:
            parts.append(text)
    # 2. orders.
    lines = ["Observed orders over h = 0.05, 0.035, 0.025 (slope: least squares of log error "
             "against log h, against the graded reference at the same dt; Richardson: from the "
             "differences of successive levels, where they shrink):", "",
             "| family | measure | slope vs reference | successive differences | Richardson p |",
             "|---|---|---|---|---|"]
    for name, dt, r in (("graded", DT, ref), ("default", DT, ref), ("graded", 0.001, ref_fine),
                        ("graded", 0.0005, load(cache, *REFERENCE_DT2)),
                        ("graded", -0.001, load(cache, *FINEST))):
        against_finest = dt < 0  # the same family against graded h 0.0125
        dt = abs(dt)
        runs = [(h, load(cache, name, h, dt)) for h in COARSE]
        runs = [(h, x) for h, x in runs if x is not None]
        label = (f"{'graded' if name == 'graded' else 'uniform'}, dt {dt:g}"
                 + (" (vs graded h 0.0125)" if against_finest else ""))
        lines += (family_orders(runs, r, label) if r is not None else
                  [f"| {label} | (no reference at dt {dt:g}) | | | |"])
    dts = (0.002, 0.001, 0.0005)
    druns = [(dt, load(cache, "graded", DT_MESH, dt)) for dt in dts]
    druns = [(dt, x) for dt, x in druns if x is not None]
    finest = druns[-1][1] if druns else None
    parts.append("\n".join(lines))
    # 3. the dt family and the time error at each h.
    if len(druns) >= 2:
        lines = [f"The dt family on graded h {DT_MESH:g}, each against the family's finest dt "
                 f"({druns[-1][0]:g}):", "", HEAD]
        for dt, x in druns[:-1]:
            lines.append(row(f"graded h {DT_MESH:g}, dt {dt:g}", measure(x, finest)))
        parts.append("\n".join(lines))
    lines = ["Backward Euler's share at each mesh: a run against the same mesh at a smaller dt "
             "(the reference's own time error is the h 0.0175 rows):", "", HEAD]
    for name in ("graded", "default"):
        for h in (*COARSE, 0.0175):
            for dt_a, dt_b in ((DT, 0.001), (0.001, 0.0005), (DT, 0.0005)):
                a, b = load(cache, name, h, dt_a), load(cache, name, h, dt_b)
                if a is not None and b is not None:
                    lines.append(row(f"{'graded' if name == 'graded' else 'uniform'} h {h:g}: "
                                     f"dt {dt_a:g} vs {dt_b:g}", measure(a, b)))
    parts.append("\n".join(lines))
    lines = ["Time orders at each graded mesh (dt 0.002, 0.001, 0.0005; slope against dt "
             "0.0005; Richardson from the successive differences):", "",
             "| family | measure | slope vs reference | successive differences | Richardson p |",
             "|---|---|---|---|---|"]
    for h in (*COARSE, 0.0175):
        runs = [(dt, load(cache, "graded", h, dt)) for dt in DTS]
        if all(x is not None for _, x in runs):
            lines += family_orders(runs, runs[-1][1], f"graded h {h:g}, dt")
    parts.append("\n".join(lines))
    best = load(cache, *REFERENCE_DT2) or ref_fine
    best_dt = 0.0005 if load(cache, *REFERENCE_DT2) is not None else 0.001
    if best is not None:
        ref_fine = best
        lines = [f"The runs against the graded reference at dt {best_dt:g} (space and time "
                 "error together):", "", HEAD]
        for name in ("graded", "default"):
            for h in (*COARSE, 0.0175):
                x = load(cache, name, h, DT)
                if x is not None:
                    lines.append(row(f"{'graded' if name == 'graded' else 'uniform'} h {h:g}, "
                                     "dt 0.002", measure(x, ref_fine)))
        for h in (*COARSE, 0.0175):
            for dt in DTS[1:]:
                x = load(cache, "graded", h, dt)
                if x is not None and (h, dt) != (0.0175, best_dt):
                    lines.append(row(f"graded h {h:g}, dt {dt:g}", measure(x, ref_fine)))
        parts.append("\n".join(lines))
    # 4. per segment at t = 0.3.
    for r, title, dt in ((ref, "the graded reference at dt 0.002", DT),
                         (ref_fine, "the graded reference at dt 0.001 (runs at dt 0.001)",
                          0.001)):
        if r is None:
            continue
        lines = [f"Per wall at t = 0.3 against {title}: each of the ten segments' "
                 "|dF| / max|F_ref| (segment 1 at s = 0: the top of the bin wall, the "
                 "transition on the hopper wall).", "",
                 "| run | wall | segments 1..10 |", "|---|---|---|"]
        for name in ("graded", "default"):
            for h in COARSE:
                x = load(cache, name, h, dt)
                if x is None:
                    continue
                for wall, w in measure(x, r)["walls"].items():
                    lines.append(f"| {'graded' if name == 'graded' else 'uniform'} h {h:g} | "
                                 f"{wall} | " + " ".join(pct(v) for v in w["per_segment"]) + " |")
        parts.append("\n".join(lines))
    parts.append("Cost (serial, `MPI.COMM_SELF`, nice 10, OPENBLAS_NUM_THREADS=1, on the shared "
                 "2-core machine):\n\n" + cost_table(cache, PLAN + [
                     ("default", h, dt) for dt in (DT, 0.001) for h in (*COARSE, 0.0175)]))
    return "\n\n".join(parts)


def plot(cache: Path, path: Path) -> None:
    """Errors over h against the graded reference at the same dt: seg and seg without the
    transition's three segments each side (left), prof and prof without them (right), for
    the graded family at dt 0.002, 0.001, 0.0005 and the uniform family at dt 0.002; the
    dotted horizontal line is the reference's own dt 0.001 against dt 0.0005."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.6))
    hs = np.array(COARSE)
    families = (("graded", DT, REFERENCE, "C0", "graded, dt 0.002"),
                ("graded", 0.001, REFERENCE_DT, "C2", "graded, dt 0.001"),
                ("graded", 0.0005, REFERENCE_DT2, "C1", "graded, dt 0.0005"),
                ("default", DT, REFERENCE, "C3", "uniform, dt 0.002"))
    for name, dt, ref_key, colour, label in families:
        ref = load(cache, *ref_key)
        runs = [load(cache, name, h, dt) for h in COARSE]
        if ref is None or any(r is None for r in runs):
            continue
        ms = [measure(r, ref) for r in runs]
        for ax, (whole, away) in zip(axes, (("seg", "seg_away3"), ("prof", "prof_away3"))):
            ax.loglog(hs, [100 * m[whole] for m in ms], "-o", color=colour,
                      label=f"{label}: whole wall")
            ax.loglog(hs, [100 * m[away] for m in ms], "--s", color=colour, mfc="none",
                      label=f"{label}: without 3 segments each side")
    a, b = load(cache, *REFERENCE_DT), load(cache, *REFERENCE_DT2)
    if a is not None and b is not None:
        m = measure(a, b)
        for ax, key in zip(axes, ("seg", "prof")):
            ax.axhline(100 * m[key], color="k", ls=":", lw=1,
                       label="the reference's dt 0.001 vs 0.0005")
    for ax, title in zip(axes, ("worst segment force", "RMS profile")):
        ax.loglog(hs, 1.0 * (hs / hs[-1]) ** 1.5, color="0.6", lw=0.8, label="slope 1.5")
        ax.set_xlabel("mesh size h (m)")
        ax.set_ylabel("error against graded h 0.0175, same dt (%)")
        ax.set_title(title)
        ax.grid(alpha=0.3, which="both")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            axis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7.5)
    fig.tight_layout(rect=(0, 0.2, 1, 1))
    fig.savefig(path, dpi=110)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("/tmp/graded_convergence"))
    parser.add_argument("--runs", default="", help="NAME@H@DT,... (default: the whole plan)")
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args(argv)
    plan = PLAN
    if args.runs:
        plan = [(r.split("@")[0], float(r.split("@")[1]), float(r.split("@")[2]))
                for r in args.runs.split(",")]
    if not args.table_only:
        for name, h, dt in plan:  # in order: the reference before the dt family
            try:
                execute(args.cache, name, h, dt)
            except Exception as err:  # noqa: BLE001 -- one failed run, not the table
                print(f"graded_convergence: {name} h={h:g} dt={dt:g} failed: {err!r}",
                      flush=True)
    text = report(args.cache)
    if args.figure:
        plot(args.cache, args.figure)
    print(text)
    (args.cache / "table.md").write_text(text + "\n")


if __name__ == "__main__":
    main()

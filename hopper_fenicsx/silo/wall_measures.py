"""Measures of wall-pressure profiles, shared by the work-precision study and a run's own
time-error estimate (time_error): facet means on a common arc-length grid, forces on ten
equal segments of a wall, and one profile against another. Pure NumPy, on rank 0's rows
(measures.WallStations, wall_pressure.csv)."""
from __future__ import annotations

import math

import numpy as np

SEGMENTS = 10
CORNER = 0.05  # share of a wall's length next to each end reported apart
GRID = 2001  # points of the common arc-length grid on which runs are compared
#: y values closer than this (m) are the same height when the two walls are averaged.
Y_DECIMALS = 6


def as_float(value) -> float:
    """A CSV cell as a float, NaN where it is empty or not a number."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def wall_profiles(rows: list[dict], t: float) -> dict:
    """Per wall: (s grid, p_n, tau) at time t on GRID points along the wall, the facet
    means of the two sides of a full model averaged (each side's own arc length)."""
    out = {}
    for wall in sorted({r["wall"] for r in rows}):
        sides = {}
        for r in rows:
            if r["wall"] == wall and abs(r["time"] - t) < 1e-9:
                sides.setdefault(r["x"] > 0, []).append((r["s"], r["p_n_facet"], r["tau_facet"]))
        if not sides:
            continue
        length = min(max(p[0] for p in side) for side in sides.values())
        s = np.linspace(0.0, length, GRID)
        curves = []
        for side in sides.values():
            table = np.array(sorted(side))
            curves.append([np.interp(s, table[:, 0], table[:, k]) for k in (1, 2)])
        p_n, tau = np.mean(np.array(curves), axis=0)
        out[wall] = (s, p_n, tau)
    return out


def segment_forces(s: np.ndarray, values: np.ndarray, segments: int = SEGMENTS) -> np.ndarray:
    """The force on each of `segments` equal parts of the wall (N per metre depth)."""
    edges = np.linspace(s[0], s[-1], segments + 1)
    forces = []
    for a, b in zip(edges[:-1], edges[1:]):
        inside = (s >= a - 1e-12) & (s <= b + 1e-12)
        ds, v = np.diff(s[inside]), values[inside]
        forces.append(float(np.sum(0.5 * (v[1:] + v[:-1]) * ds)))  # the trapezoid rule
    return np.array(forces)


def on_grid(profile, s_ref):
    """A (s, p_n, tau) profile resampled on the arc lengths s_ref (the wall lengths of two
    meshes agree to rounding; the profile is stretched onto the reference's)."""
    s, p, tau = profile
    stretched = s * (s_ref[-1] / s[-1])
    return np.interp(s_ref, stretched, p), np.interp(s_ref, stretched, tau)


def compare_profiles(profile, reference) -> dict:
    """One wall's (s, p_n, tau) profile against a reference one, each measure relative to
    the reference's largest value of it: `profile` (RMS of p_n without the CORNER share
    next to each end), `corner` (the same at the ends), `segment_normal`/`segment_shear`
    (the worst of the SEGMENTS forces), `resultant_normal`/`resultant_shear`."""
    s_ref, p_ref, tau_ref = reference
    p, tau = on_grid(profile, s_ref)
    inner = (s_ref >= CORNER * s_ref[-1]) & (s_ref <= (1 - CORNER) * s_ref[-1])
    peak = max(float(np.max(np.abs(p_ref))), 1e-300)
    value = {"profile": float(np.sqrt(np.mean((p - p_ref)[inner] ** 2))) / peak,
             "corner": float(np.sqrt(np.mean((p - p_ref)[~inner] ** 2))) / peak}
    for name, a, b in (("normal", p, p_ref), ("shear", tau, tau_ref)):
        fa, fb = segment_forces(s_ref, a), segment_forces(s_ref, b)
        value[f"segment_{name}"] = (float(np.max(np.abs(fa - fb)))
                                    / max(float(np.max(np.abs(fb))), 1e-300))
        value[f"resultant_{name}"] = (abs(float(fa.sum() - fb.sum()))
                                      / max(abs(float(fb.sum())), 1e-300))
    return value


def wall_profile(rows: list[dict], wall: str, time: float,
                 column: str = "p_n_facet") -> tuple[np.ndarray, np.ndarray, bool]:
    """(y, pressure) of `wall` at `time`, sorted by y: `column` (p_n if it is absent).

    Where both sides of a full model (x < 0 and x > 0) have a station at the same height
    (y rounded to Y_DECIMALS), p_n is the mean of the two sides; otherwise the stations are
    returned as they are.  The flag says whether any height was averaged.
    """
    groups: dict[float, dict[str, list[float]]] = {}
    for r in rows:
        if r["wall"] != wall or as_float(r["time"]) != time:
            continue
        y, x, p = as_float(r["y"]), as_float(r["x"]), as_float(r.get(column, r["p_n"]))
        side = "left" if x < 0 else "right"
        groups.setdefault(round(y, Y_DECIMALS), {"left": [], "right": []})[side].append(p)
    ys, ps, averaged = [], [], False
    for y in sorted(groups):
        left, right = groups[y]["left"], groups[y]["right"]
        if left and right:
            ys.append(y)
            ps.append(0.5 * (np.mean(left) + np.mean(right)))
            averaged = True
        else:
            for p in left + right:
                ys.append(y)
                ps.append(p)
    return np.array(ys, dtype=float), np.array(ps, dtype=float), averaged

"""Measures of wall-pressure profiles, shared by the work-precision study and a run's own
time-error estimate (time_error): facet means on a common arc-length grid, forces on ten
equal segments of a wall, and one profile against another. Pure NumPy, on rank 0's rows
(measures.WallStations, wall_pressure.csv)."""
from __future__ import annotations

import math

import numpy as np

SEGMENTS = 10
CORNER = 0.05  # share of a wall's length next to each end reported apart
# Segments of each wall next to the bin-hopper transition reported apart as its band: the
# shear bands rooted at that re-entrant corner move the pressures there by 2-9% between
# meshes and steps without converging (docs/accuracy.md), while three segments out the
# walls agree to 1-2% (docs/graded-convergence.md).
TRANSITION_SEGMENTS = 3
GRID = 2001  # points of the common arc-length grid on which runs are compared
#: y values closer than this (m) are the same height when the two walls are averaged.
Y_DECIMALS = 6


def as_float(value) -> float:
    """A CSV cell as a float, NaN where it is empty or not a number."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def right_side(row: dict, centre: float = 0.0) -> bool:
    """Whether a full plane model's station is on its right wall line: right of the
    outlet's centre x = `centre` (BinHopper.outlet_offset), which parts the two hopper
    walls as well as the bin walls, wherever the outlet is."""
    return as_float(row["x"]) > centre


def wall_profiles(rows: list[dict], t: float) -> dict:
    """Per wall: (s grid, p_n, tau) at time t on GRID points along the wall, the facet
    means of the two sides of a full model averaged (each side's own arc length)."""
    out = {}
    for wall in sorted({r["wall"] for r in rows}):
        sides = {}
        for r in rows:
            if r["wall"] == wall and abs(r["time"] - t) < 1e-9:
                sides.setdefault(right_side(r), []).append((r["s"], r["p_n_facet"], r["tau_facet"]))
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


def compare_profiles(profile, reference, transition_at_start: bool | None = None) -> dict:
    """One wall's (s, p_n, tau) profile against a reference one, each measure relative to
    the reference's largest value of it: `profile` (RMS of p_n without the CORNER share
    next to each end), `corner` (the same at the ends), `segment_normal`/`segment_shear`
    (the worst of the SEGMENTS forces), `resultant_normal`/`resultant_shear`.

    For a wall that ends at the bin-hopper transition (`transition_at_start`: whether that
    end is s = 0), `segment_normal_away`/`profile_away` leave its TRANSITION_SEGMENTS next
    to the transition out, and `transition` is the worst segment force among them; on
    other walls the away measures are the whole wall's."""
    s_ref, p_ref, tau_ref = reference
    p, tau = on_grid(profile, s_ref)
    length = s_ref[-1]
    inner = (s_ref >= CORNER * length) & (s_ref <= (1 - CORNER) * length)
    peak = max(float(np.max(np.abs(p_ref))), 1e-300)
    rms = lambda where: float(np.sqrt(np.mean((p - p_ref)[where] ** 2))) / peak  # noqa: E731
    value = {"profile": rms(inner), "corner": rms(~inner)}
    for name, a, b in (("normal", p, p_ref), ("shear", tau, tau_ref)):
        fa, fb = segment_forces(s_ref, a), segment_forces(s_ref, b)
        scale = max(float(np.max(np.abs(fb))), 1e-300)
        value[f"segment_{name}"] = float(np.max(np.abs(fa - fb))) / scale
        value[f"resultant_{name}"] = (abs(float(fa.sum() - fb.sum()))
                                      / max(abs(float(fb.sum())), 1e-300))
        if name == "normal":
            per = np.abs(fa - fb) / scale
    if transition_at_start is None:
        value.update(segment_normal_away=value["segment_normal"],
                     profile_away=value["profile"])
        return value
    band = np.arange(TRANSITION_SEGMENTS) if transition_at_start else \
        np.arange(SEGMENTS - TRANSITION_SEGMENTS, SEGMENTS)
    to_transition = s_ref if transition_at_start else length - s_ref
    near = to_transition < TRANSITION_SEGMENTS * length / SEGMENTS - 1e-12
    value["segment_normal_away"] = float(np.max(np.delete(per, band)))
    value["profile_away"] = rms(inner & ~near)
    value["transition"] = float(np.max(per[band]))
    return value


def transition_ends(rows: list[dict], walls: dict, transition_y: float) -> dict:
    """Per wall name in `walls` (the bin and hopper walls' names): whether its end at the
    bin-hopper transition (height `transition_y`) is its s = 0 end, from its stations."""
    out = {}
    for wall in walls:
        side = [r for r in rows if r["wall"] == wall and r["x"] >= 0]
        if not side:
            continue
        first = min(side, key=lambda r: r["s"])
        last = max(side, key=lambda r: r["s"])
        out[wall] = abs(first["y"] - transition_y) < abs(last["y"] - transition_y)
    return out


def wall_profile(rows: list[dict], wall: str, time: float, column: str = "p_n_facet",
                 centre: float = 0.0) -> tuple[np.ndarray, np.ndarray, bool]:
    """(y, pressure) of `wall` at `time`, sorted by y: `column` (p_n if it is absent).

    Where both sides of a full model (parted at x = `centre`: `right_side`) have a station
    at the same height (y rounded to Y_DECIMALS), p_n is the mean of the two sides;
    otherwise the stations are returned as they are.  The flag says whether any height
    was averaged.
    """
    groups: dict[float, dict[str, list[float]]] = {}
    for r in rows:
        if r["wall"] != wall or as_float(r["time"]) != time:
            continue
        y, p = as_float(r["y"]), as_float(r.get(column, r["p_n"]))
        side = "right" if right_side(r, centre) else "left"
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


def depth_band_gaps(solid: list[dict], section: list[dict], bands: int) -> list[tuple]:
    """A 3-D round wall against the same wall of the axisymmetric section, at one time: per
    depth band of equal height over the 3-D stations' z, (z low, z high, stations, the 3-D
    facet means' mean, the section's interpolated at the same stations, their gap as a share
    of the section's largest pressure). `solid` rows have z, `section` rows y (the same
    height)."""
    y = np.array([r["y"] for r in section])
    order = np.argsort(y)
    p_section = np.array([r["p_n_facet"] for r in section])[order]
    z = np.array([r["z"] for r in solid])
    p_solid = np.array([r["p_n_facet"] for r in solid])
    expected = np.interp(z, y[order], p_section)
    largest = np.abs(p_section).max()
    edges = np.linspace(z.min(), z.max(), bands + 1)
    which = np.clip(np.digitize(z, edges) - 1, 0, bands - 1)
    out = []
    for k in range(bands):
        band = which == k
        if band.any():
            a, b = p_solid[band].mean(), expected[band].mean()
            out.append((edges[k], edges[k + 1], int(band.sum()), a, b, (a - b) / largest))
    return out

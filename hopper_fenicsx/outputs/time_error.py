"""A run's own time-discretisation error (`time.error_estimate = true`): the wall pressures
of the run against a companion run at twice its step, each as a mean over the window before
every output time.

Why a companion and not a per-step estimate: on the discharge, a per-step estimate (backward
Euler against the linear extrapolation of the last two steps, Milne's device) of the wall
pressures and of the wall velocities fell like dt, not like dt^2 (stick-slip and plastic
switching make the signals non-smooth in time), and the error at t = 0.3 s is mostly carried
from the gate opening by the plastic state, which no local estimate sees. Backward Euler's
global error is of order 1 in dt (docs/work-precision), so with q_dt = q + C dt the run's
error is q_dt - q = q_2dt - q_dt: the difference from the companion, no factor. BDF2
(`time.scheme = "bdf2"`) gets no factor of 1/3 either: on the discharge it was not second
order at dt 0.004-0.001 (docs/accuracy.md, "The time integrator"). Window means
because the instantaneous pressures carry the gate opening's elastic ringing, whose phase
the two step sizes damp differently.

Pure NumPy on rank 0's wall-station rows (measures.WallStations), like wall_measures.
"""
from __future__ import annotations

import numpy as np

from hopper_fenicsx.silo.wall_measures import compare_profiles, wall_profiles

WINDOW = 0.04  # s, the work-precision study's window (about one period of the ringing)
MEASURES = ("segment_normal", "segment_shear", "profile")


class WindowMeans:
    """Running means of every wall station's facet-mean pressure and shear over
    [max(0, T - window), T], for each time T of `times`, by the trapezoid rule over the
    sampled steps (linear between them). A run must sample every step that ends within
    `window + dt` before some T (`wants`), and its start."""

    def __init__(self, times, window: float = WINDOW, dt: float = 0.0):
        self.times = sorted(float(t) for t in times)
        self.window, self.dt = float(window), float(dt)
        self.layout = None  # (wall, x, y, s) of each station, fixed by the first sample
        self.previous = None  # (t, values) of the last sample
        self.sums = {}

    def wants(self, t: float) -> bool:
        return any(T - self.window - 1.01 * self.dt <= t <= T + 1e-12 for T in self.times)

    def add(self, t: float, rows: list[dict]) -> None:
        values = np.array([[r["p_n_facet"], r["tau_facet"]] for r in rows], dtype=float)
        if self.layout is None:
            self.layout = [(r["wall"], r["x"], r["y"], r["s"]) for r in rows]
        if self.previous is not None:
            t0, v0 = self.previous
            for T in self.times:
                a, b = max(t0, T - self.window, 0.0), min(t, T)
                if b <= a + 1e-12:
                    continue
                slope = (values - v0) / (t - t0)
                va, vb = v0 + slope * (a - t0), v0 + slope * (b - t0)
                self.sums[T] = self.sums.get(T, 0.0) + 0.5 * (va + vb) * (b - a)
        self.previous = (float(t), values)

    def profiles(self) -> dict:
        """{T: {wall: (s, p_n, tau)}} of the window means (wall_measures.wall_profiles)."""
        out = {}
        for T, total in self.sums.items():
            mean = total / (T - max(0.0, T - self.window))
            rows = [{"time": T, "wall": w, "x": x, "y": y, "s": s, "p_n_facet": p,
                     "tau_facet": tau} for (w, x, y, s), (p, tau) in zip(self.layout, mean)]
            out[T] = wall_profiles(rows, T)
        return out

    # checkpoints (JSON)
    def state(self) -> dict:
        return {"layout": self.layout,
                "previous": None if self.previous is None else
                [self.previous[0], self.previous[1].tolist()],
                "sums": [[T, np.asarray(v).tolist()] for T, v in self.sums.items()]}

    def restore(self, state: dict) -> None:
        self.layout = [tuple(x) for x in state["layout"]] if state["layout"] else None
        previous = state["previous"]
        self.previous = None if previous is None else (previous[0], np.array(previous[1]))
        self.sums = {float(T): np.array(v) for T, v in state["sums"]}


def estimate(run: dict, companion: dict) -> dict:
    """The run's error from its window means and the companion's (both
    WindowMeans.profiles()): per output time and overall the worst wall's `MEASURES`,
    relative to the run's own largest value of each on that wall."""
    per_time = {}
    for T, walls in sorted(run.items()):
        if T not in companion:
            continue
        values = [compare_profiles(companion[T][w], walls[w]) for w in walls if w in companion[T]]
        per_time[f"{T:g}"] = {m: max(v[m] for v in values) for m in MEASURES}
    overall = {m: max((v[m] for v in per_time.values()), default=None) for m in MEASURES}
    return {**overall, "at": per_time}

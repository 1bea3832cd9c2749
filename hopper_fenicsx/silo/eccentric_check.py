"""The design check of a round 3-D silo: its bin wall's pressure around the circumference at
three depths, filling against Janssen and discharge against EN 1991-4's flow channel
(silo.eccentric), with the channel read off the run: the arc of wall that slides at least
half as fast as the fastest station at that depth. Written into report.md (outputs.report)
in place of the section's zone-by-zone check. Pure NumPy on the wall rows; the bin wall by
role. Definitions and runs: docs/eccentric-discharge.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopper_fenicsx.scene.geometry import BIN_WALL
from hopper_fenicsx.silo import eccentric, references

DEPTHS = (0.25, 0.5, 0.75)  # of the fill height below the fill's surface
ANGLE_BINS = 24  # 15 degrees a bin around the wall
SLIDING_SHARE = 0.5  # of the fastest sliding speed at a depth: the channel's arc at the wall
BAND = 0.75  # of mesh_size: the height band whose stations make a depth's profile
BESIDE = 45.0  # degrees on either side of the channel's arc: where p_hae is looked for


@dataclass(frozen=True)
class Ring:
    """The bin wall's stations at one depth and time, binned by angle (degrees in
    (-180, 180], 0 on the side the outlet is offset to)."""
    depth: float
    z: float
    angle: np.ndarray  # bin centres
    p_n: np.ndarray  # mean facet pressure per bin, Pa (NaN where a bin has no station)
    v_t: np.ndarray  # mean sliding speed per bin, m/s

    def channel_arc(self) -> tuple[float, float]:
        """(low, high) angles of the contiguous arc around the fastest bin where the wall
        slides at SLIDING_SHARE of that bin's speed or more; (nan, nan) if nothing slides."""
        speed = np.nan_to_num(self.v_t, nan=0.0)
        peak = int(np.argmax(speed))
        if not speed[peak] > 0:
            return math.nan, math.nan
        fast = speed >= SLIDING_SHARE * speed[peak]
        n, width = len(speed), 360.0 / len(speed)
        if fast.all():
            return -180.0, 180.0
        low = high = peak
        while fast[(low - 1) % n]:
            low -= 1
        while fast[(high + 1) % n]:
            high += 1
        return self.angle[peak] - (peak - low + 0.5) * width, \
            self.angle[peak] + (high - peak + 0.5) * width

    def mean_within(self, low: float, high: float) -> float:
        inside = _within(self.angle, low, high) & np.isfinite(self.p_n)
        return float(np.mean(self.p_n[inside])) if inside.any() else math.nan

    def largest_beside(self, low: float, high: float) -> float:
        """The largest pressure within BESIDE degrees of the arc on either side."""
        near = _within(self.angle, low - BESIDE, high + BESIDE)
        beside = near & ~_within(self.angle, low, high) & np.isfinite(self.p_n)
        return float(np.max(self.p_n[beside])) if beside.any() else math.nan


def _within(angle: np.ndarray, low: float, high: float) -> np.ndarray:
    """Angles in [low, high] (degrees, the arc may pass +-180)."""
    return ((angle - low) % 360.0) <= (high - low)


def ring(rows: list[dict], wall: str, t: float, z: float, band: float, depth: float) -> Ring:
    """The Ring of `wall`'s stations at time t within `band` of height z."""
    sel = [r for r in rows if r["wall"] == wall and abs(r["time"] - t) < 1e-9
           and abs(r["z"] - z) <= band]
    angle = np.array([(r["theta"] + 180.0) % 360.0 - 180.0 for r in sel])
    edges = np.linspace(-180.0, 180.0, ANGLE_BINS + 1)
    which = np.clip(np.digitize(angle, edges) - 1, 0, ANGLE_BINS - 1)
    means = []
    for key in ("p_n_facet", "v_t"):
        values = np.array([abs(r[key]) if key == "v_t" else r[key] for r in sel])
        total = np.bincount(which, values, ANGLE_BINS) if len(sel) else np.zeros(ANGLE_BINS)
        count = np.bincount(which, minlength=ANGLE_BINS) if len(sel) else total
        with np.errstate(invalid="ignore"):
            means.append(np.where(count > 0, total / np.maximum(count, 1), np.nan))
    return Ring(depth, z, 0.5 * (edges[:-1] + edges[1:]), *means)


class EccentricCheck:
    """The rings of one run and EN 1991-4's pressures at their depths (see the module)."""

    def __init__(self, scene, wall_rows: list[dict]):
        self.scene = scene
        self.geometry = g = scene.geometry
        m = scene.material
        self.wall = scene.boundary_with_role(BIN_WALL)
        self.mu = scene.wall_friction(BIN_WALL)
        self.K = references.en1991_lateral_pressure_ratio(m.phi)
        self.radius = 0.5 * g.bin_width
        times = sorted({float(r["time"]) for r in wall_rows})
        self.discharges = not scene.loading.quasi_static and len(times) > 1
        self.filling_time = times[0] if self.discharges else times[-1]
        self.discharge_time = times[-1] if self.discharges else None
        # the states read: the filling one, and the discharge's last (t = 0 is a time)
        self.times = tuple(t for t in (self.filling_time, self.discharge_time)
                           if t is not None)
        band = BAND * g.mesh_size
        self.rings = {}
        for share in DEPTHS:
            depth = share * g.fill_height
            for t in self.times:
                self.rings[(share, t)] = ring(wall_rows, self.wall, t, g.top_z - depth,
                                              band, depth)
        self.channels = {G: eccentric.flow_channel(self.radius, G, self.mu, m.phi)
                         for G in eccentric.CHANNEL_SHARES}

    def en(self, depth: float, G: float) -> dict:
        m = self.scene.material
        values = eccentric.channel_pressures(depth, self.channels[G], m.rho,
                                             self.scene.loading.gravity, self.mu, m.phi,
                                             self.K)
        return {k: float(v) for k, v in values.items()}

    def nearest_channel(self, arc_degrees: float) -> float:
        """The share G of EN's channel whose wall arc is nearest `arc_degrees`."""
        return min(self.channels, key=lambda G: abs(
            2 * math.degrees(self.channels[G].theta_c) - arc_degrees))

    def markdown(self) -> str:
        g, m = self.geometry, self.scene.material
        e = g.outlet_offset
        lines = [f"# Design report: {self.scene.name}", "",
                 "The bin wall's pressure around the circumference at three depths, against "
                 "EN 1991-4: Janssen's filling pressure p_hf (A/U = r/2) and, in discharge, "
                 "the large eccentric discharge's flow channel (5.2.4.3): p_hce on the arc "
                 "it touches, p_hae = 2 p_hf - p_hce beside it. Mean characteristic values, "
                 "no partial factors, no patch loads; pressures in kPa, the computed ones "
                 "the wall facets' means in 15-degree bins.", "",
                 "| | |", "|---|---|",
                 f"| geometry | 3d round: bin diameter {g.bin_width:g} m, fill height "
                 f"{g.fill_height:g} m, hopper {g.hopper}, outlet {g.outlet_width:g} m, "
                 f"offset e_o = {e:g} m (e_o / d = {e / g.bin_width:.2f}; EN's large "
                 "eccentricity: above 0.25) |",
                 f"| material | phi = {m.phi:g} deg, rho = {m.rho:g} kg/m3; bin wall mu_w = "
                 f"{self.mu:g} |",
                 f"| EN 1991-4 | K = 1.1 (1 - sin phi) = {self.K:.3f}; channels r_c / r = "
                 + ", ".join(f"{G:g} (wall arc {2 * math.degrees(c.theta_c):.0f} deg)"
                             for G, c in self.channels.items()) + " |",
                 f"| filling state | t = {self.filling_time:g} s |",
                 "| discharge state | " + (f"t = {self.discharge_time:g} s |"
                                           if self.discharges else "none |"),
                 "", "## Filling", "",
                 "| depth (m) | z (m) | computed mean | lowest | highest | EN p_hf | ratio |",
                 "|---|---|---|---|---|---|---|"]
        for share in DEPTHS:
            r = self.rings[(share, self.filling_time)]
            p_hf = self.en(r.depth, eccentric.CHANNEL_SHARES[0])["p_hf"]
            mean = float(np.nanmean(r.p_n))
            lines.append(f"| {r.depth:.2f} | {r.z:.2f} | {mean / 1e3:.2f} | "
                         f"{np.nanmin(r.p_n) / 1e3:.2f} | {np.nanmax(r.p_n) / 1e3:.2f} | "
                         f"{p_hf / 1e3:.2f} | {mean / p_hf:.2f} |")
        lines += ["", "## Discharge: the flow channel at the wall", ""]
        if not self.discharges:
            return "\n".join(lines + ["None: this run does not discharge.", ""])
        lines += ["The computed channel: the arc where the wall slides at "
                  f"{SLIDING_SHARE:g} of the depth's fastest station or more; EN's channel "
                  "the one of the three whose wall arc is nearest it.", "",
                  "| depth (m) | computed arc (deg) | EN r_c / r | on the arc | EN p_hce | "
                  f"largest within {BESIDE:g} deg beside it | EN p_hae | elsewhere (mean) | "
                  "EN p_hf |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for share in DEPTHS:
            r = self.rings[(share, self.discharge_time)]
            low, high = r.channel_arc()
            if not math.isfinite(low):
                lines.append(f"| {r.depth:.2f} | nothing slides | | | | | | | |")
                continue
            if high - low >= 360.0 - 1e-9:
                lines.append(f"| {r.depth:.2f} | the whole wall slides: no channel | | "
                             f"{np.nanmean(r.p_n) / 1e3:.2f} | | | | | |")
                continue
            G = self.nearest_channel(high - low)
            en = self.en(r.depth, G)
            lines.append(
                f"| {r.depth:.2f} | {high - low:.0f} ({low:.0f} to {high:.0f}) | {G:g} | "
                f"{r.mean_within(low, high) / 1e3:.2f} | {en['p_hce'] / 1e3:.2f} | "
                f"{r.largest_beside(low, high) / 1e3:.2f} | {en['p_hae'] / 1e3:.2f} | "
                f"{_mean_outside(r, low, high) / 1e3:.2f} | {en['p_hf'] / 1e3:.2f} |")
        lines += ["", "The figure: `figures/eccentric.png`.", ""]
        return "\n".join(lines)


def _mean_outside(r: Ring, low: float, high: float) -> float:
    outside = ~_within(r.angle, low, high) & np.isfinite(r.p_n)
    return float(np.mean(r.p_n[outside])) if outside.any() else math.nan


def applies(scene) -> bool:
    """A round 3-D silo with a bin wall (by role) and phi > 0."""
    from hopper_fenicsx.scene.geometry_3d import Silo3D
    return (isinstance(scene.geometry, Silo3D) and scene.geometry.is_round
            and scene.boundary_with_role(BIN_WALL) is not None and scene.material.phi > 0)

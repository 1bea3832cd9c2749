"""The design check: a run's wall pressures against EN 1991-4's filling and discharge
pressures, zone by zone, as a silo engineer reads them (written by outputs.report).

Janssen with K = 1.1 (1 - sin phi) and A/U in the bin, C_h by slenderness for discharge, the
hopper's F_f and F_e with S = 1 (wedge) or 2 (cone); the computed pressures are the wall
facets' means, the filling state at rest and the discharge state an envelope over the
output times. Walls by role, dimensions from Scene.silo_geometry. Pure NumPy on the wall
rows. What EN 1991-4 is taken to say: docs/silo-design.md, "The design check's definitions".
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL
from hopper_fenicsx.silo import references
from hopper_fenicsx.silo.wall_measures import CORNER, wall_profile

BIN_ZONES = ("upper third", "middle third", "lower third")
HOPPER_ZONES = ("upper half", "lower half")
#: Of the hopper's height below the transition: where the switch pressure is looked for.
SWITCH_BAND = 0.15


def discharge_factor(slenderness: float) -> float:
    """EN 1991-4's bin discharge factor C_h by the silo's slenderness h/d (see the module)."""
    if slenderness >= 2.0:
        return 1.15
    if slenderness <= 1.0:
        return 1.0
    return 1.0 + 0.15 * (slenderness - 1.0)


@dataclass(frozen=True)
class Zone:
    wall: str  # the wall's role (BIN_WALL, HOPPER_WALL), whatever the boundary's name
    name: str
    y_low: float
    y_high: float
    computed_filling: float  # Pa, mean over the zone's stations
    en_filling: float
    computed_discharge: float  # nan without a discharge
    en_discharge: float

    @property
    def filling_ratio(self) -> float:
        return self.computed_filling / self.en_filling

    @property
    def discharge_ratio(self) -> float:
        return self.computed_discharge / self.en_discharge


class DesignCheck:
    """The EN 1991-4 curves of one scene and its computed profiles (see the module)."""

    def __init__(self, scene, wall_rows: list[dict]):
        self.scene = scene
        self.geometry = g = scene.silo_geometry()
        m = scene.material
        # The boundary names of the two walls (the rows' "wall"): asked by role.
        self.names = {role: scene.boundary_with_role(role) for role in (BIN_WALL, HOPPER_WALL)}
        self.round = g.axisymmetric
        self.K = references.en1991_lateral_pressure_ratio(m.phi)
        self.slenderness = g.fill_height / g.bin_width
        self.C_h = discharge_factor(self.slenderness)
        self.mu_bin = scene.wall_friction(BIN_WALL)
        self.mu_hopper = scene.wall_friction(HOPPER_WALL)
        times = sorted({float(r["time"]) for r in wall_rows})
        self.discharges = not scene.loading.quasi_static and len(times) > 1
        self.filling_time = times[0] if self.discharges else times[-1]
        self.discharge_times = times[1:] if self.discharges else []
        self.rows = wall_rows
        self._profiles = {}
        self.hopper_info = {
            "F_f": 1.0 if self.mu_hopper == 0 else references.filling_hopper_factor(
                self.mu_hopper, g.half_angle),
            "F_e": references.discharge_hopper_factor(m.phi, self.mu_hopper, g.half_angle),
            "S": g.hopper_shape_factor,
        }

    # --- EN 1991-4 ------------------------------------------------------------------------
    def en_bin(self, y, discharge: bool = False) -> np.ndarray:
        g, m = self.geometry, self.scene.material
        p = references.janssen_pressure(g.top_y - np.asarray(y, float), m.rho,
                                        self.scene.loading.gravity, g.hydraulic_radius,
                                        self.mu_bin, self.K)
        return self.C_h * p if discharge else p

    def en_hopper(self, y, discharge: bool = False) -> np.ndarray:
        g, m = self.geometry, self.scene.material
        curves = references.hopper_reference_pressures(
            y, bin_width=g.bin_width, outlet_width=g.outlet_width, half_angle=g.half_angle,
            fill_height=g.fill_height, rho=m.rho, g=self.scene.loading.gravity, phi=m.phi,
            mu_w_bin=self.mu_bin, mu_w_hopper=self.mu_hopper, K=self.K,
            S=g.hopper_shape_factor, hydraulic_radius=g.hydraulic_radius)
        return curves["discharge" if discharge else "filling"]

    # --- computed -------------------------------------------------------------------------
    def profile(self, wall: str, discharge: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(y, p_n) of the wall with role `wall` (BIN_WALL, HOPPER_WALL): the filling state,
        or the discharge envelope (NaN without one).
        Kept once made: the zones, the switch, the overpressure and the figure all read
        the same profiles, and an envelope walks every output time's rows."""
        key = (wall, discharge)
        if key not in self._profiles:
            self._profiles[key] = self._profile(wall, discharge)
        return self._profiles[key]

    def _profile(self, wall: str, discharge: bool) -> tuple[np.ndarray, np.ndarray]:
        name = self.names[wall]
        centre = self.geometry.outlet_offset
        y, p, _ = wall_profile(self.rows, name, self.filling_time, centre=centre)
        if not discharge:
            return y, p
        if not self.discharge_times:
            return y, np.full_like(p, np.nan)
        envelope = np.full_like(p, -np.inf)
        for t in self.discharge_times:
            y_t, p_t, _ = wall_profile(self.rows, name, t, centre=centre)
            if len(y_t) == len(y) and np.allclose(y_t, y):
                envelope = np.maximum(envelope, p_t)
        return y, envelope

    def zones(self) -> list[Zone]:
        g = self.geometry
        H, top = g.transition_y, g.top_y
        out = []
        walls = ((BIN_WALL, BIN_ZONES, H, top, self.en_bin),
                 (HOPPER_WALL, HOPPER_ZONES, 0.0, H, self.en_hopper))
        for wall, names, low, high, en in walls:
            y, filling = self.profile(wall)
            _, discharge = self.profile(wall, discharge=True)
            edges = np.linspace(high, low, len(names) + 1)
            for name, y_high, y_low in zip(names, edges[:-1], edges[1:]):
                inside = (y >= y_low) & (y <= y_high)
                if not inside.any():
                    continue
                out.append(Zone(wall, name, float(y_low), float(y_high),
                                float(np.mean(filling[inside])),
                                float(np.mean(en(y[inside]))),
                                float(np.mean(discharge[inside])),
                                float(np.mean(en(y[inside], discharge=True)))))
        return out

    def switch(self) -> tuple[float, float, float]:
        """(computed, EN, height): the largest discharge pressure on the hopper wall within
        SWITCH_BAND of its height below the transition, without the CORNER share of the wall
        next to it (see `corner`), against EN's F_e p_vft there."""
        H = self.geometry.transition_y
        en = float(self.en_hopper(np.array([H]), discharge=True)[0])
        computed, y = self._largest((1 - SWITCH_BAND) * H, self.corner_low)
        return computed, en, y

    def corner(self) -> tuple[float, float]:
        """(computed, height): the largest discharge pressure in the CORNER share of the
        hopper wall next to the transition, reported apart. The transition is re-entrant:
        continuous velocities must be tangent to both walls at the corner node, which stops
        there, and the flow turning past it loads the first element with a peak of about
        the same height on every mesh but one element wide (the untuned scene of issue 14:
        the corner node slides at 1% of its neighbour's speed, its facet's mean is 179, 175
        and 193 kPa at h = 0.05, 0.03 and 0.02 against 79-111 kPa just below): no
        resultant in the limit, so not the design's switch pressure."""
        return self._largest(self.corner_low, self.geometry.transition_y + 1e-9)

    @property
    def corner_low(self) -> float:
        """The lower end (y) of the hopper wall's CORNER share next to the transition."""
        return (1 - CORNER) * self.geometry.transition_y

    def _largest(self, low: float, high: float) -> tuple[float, float]:
        """(the discharge envelope's largest value, its y) over hopper stations with low <=
        y < high; NaNs without a discharge or a station there."""
        y, envelope = self.profile(HOPPER_WALL, discharge=True)
        band = (y >= low) & (y < high)
        if not band.any() or not np.isfinite(envelope[band]).any():
            return math.nan, math.nan
        i = np.flatnonzero(band)[np.nanargmax(envelope[band])]
        return float(envelope[i]), float(y[i])

    def overpressure(self) -> dict:
        """wall's role -> (y, computed discharge / filling, EN's factor at y)."""
        out = {}
        for wall, en in ((BIN_WALL, self.en_bin), (HOPPER_WALL, self.en_hopper)):
            y, filling = self.profile(wall)
            _, discharge = self.profile(wall, discharge=True)
            with np.errstate(divide="ignore", invalid="ignore"):
                out[wall] = (y, discharge / filling, en(y, discharge=True) / en(y))
        return out

    # --- the report -----------------------------------------------------------------------
    def forms_used(self) -> str:
        if self.round:
            return "round silo: circular bin (hydraulic radius D/4), conical hopper (S = 2)"
        return "plane silo: plane bin (hydraulic radius B/2), wedge hopper (S = 1)"

    def markdown(self) -> str:
        g, m = self.geometry, self.scene.material
        lines = [f"# Design report: {self.scene.name}", "",
                 f"The computed wall pressures against EN 1991-4 ({self.forms_used()}). "
                 "Mean characteristic values, no partial factors, no patch loads; "
                 "pressures in kPa, the computed ones the wall facets' means.", "",
                 "| | |", "|---|---|",
                 f"| geometry | {g.model}: bin {'diameter' if self.round else 'width'} "
                 f"{g.bin_width:g} m, fill height {g.fill_height:g} m, hopper half-angle "
                 f"{g.half_angle:g} deg, outlet {g.outlet_width:g} m"
                 + (_offset_note(g) if g.outlet_offset > 0 else "") + " |",
                 f"| material | phi = {m.phi:g} deg, rho = {m.rho:g} kg/m3; walls: bin mu_w = "
                 f"{self.mu_bin:g}, hopper mu_w = {self.mu_hopper:g} |",
                 f"| EN 1991-4 | K = 1.1 (1 - sin phi) = {self.K:.3f}; h/d = "
                 f"{self.slenderness:.2f}, C_h = {self.C_h:.3f}; F_f = "
                 f"{self.hopper_info['F_f']:.3f}, F_e = {self.hopper_info['F_e']:.3f}, "
                 f"S = {self.hopper_info['S']:g}, C_b = 1 |",
                 f"| filling state | t = {self.filling_time:g} s |",
                 "| discharge state | " + (
                     f"the envelope over t = {self.discharge_times[0]:g} ... "
                     f"{self.discharge_times[-1]:g} s ({len(self.discharge_times)} outputs) |"
                     if self.discharge_times else "none: this run does not discharge |"),
                 "", "## Zone by zone", "",
                 "| wall | zone | y (m) | filling | EN filling | ratio | discharge | "
                 "EN discharge | ratio |", "|---|---|---|---|---|---|---|---|---|"]
        for z in self.zones():
            lines.append(
                f"| {z.wall.replace('_', ' ')} | {z.name} | {z.y_low:.2f}-{z.y_high:.2f} | "
                f"{z.computed_filling / 1e3:.2f} | {z.en_filling / 1e3:.2f} | "
                f"{z.filling_ratio:.2f} | {_kpa(z.computed_discharge)} | "
                f"{z.en_discharge / 1e3:.2f} | {_ratio(z.discharge_ratio)} |")
        computed, en, y = self.switch()
        lines += ["", "## The switch pressure at the transition", ""]
        if math.isfinite(computed):
            at_corner, corner_y = self.corner()
            lines.append(f"The largest discharge pressure on the hopper wall within "
                         f"{100 * SWITCH_BAND:g}% of its height below the transition, "
                         f"without the {100 * CORNER:g}% next to it: "
                         f"**{computed / 1e3:.2f} kPa** at y = {y:.3f} m, against EN's "
                         f"F_e p_vft = {en / 1e3:.2f} kPa at the transition "
                         f"(ratio {computed / en:.2f}).")
            if math.isfinite(at_corner):
                lines += ["", f"Reported apart, the {100 * CORNER:g}% next to the corner: "
                          f"{at_corner / 1e3:.2f} kPa at y = {corner_y:.3f} m. The corner is "
                          "re-entrant: the velocity stops at its node, and the flow turning "
                          "past it loads the first element with a peak of about the same "
                          "height on every mesh but one element wide, so with no resultant "
                          "as the mesh is refined: not a design pressure."]
        else:
            lines.append(f"No discharge: EN's F_e p_vft at the transition is "
                         f"{en / 1e3:.2f} kPa.")
        lines += ["", "## The discharge overpressure factor", ""]
        if self.discharge_times:
            lines += ["Discharge over filling pressure, computed against EN's factor "
                      "(C_h on the bin, F_e / F_f on the hopper), mean and largest by wall:",
                      "", "| wall | computed mean | computed largest | EN |",
                      "|---|---|---|---|"]
            for wall, (_, computed_f, en_f) in self.overpressure().items():
                finite = np.isfinite(computed_f)
                if finite.any():
                    lines.append(f"| {wall.replace('_', ' ')} | "
                                 f"{np.mean(computed_f[finite]):.2f} | "
                                 f"{np.max(computed_f[finite]):.2f} | "
                                 f"{np.nanmean(en_f):.2f} |")
        else:
            lines.append("Not computed: this run does not discharge.")
        lines += ["", "The figure: `figures/design.png`.", ""]
        return "\n".join(lines)


def flow_section(flow: dict | None) -> str:
    """The report's flow-pattern section (flow_pattern.py's reading of the last state)."""
    if flow is None:
        return ""
    share = 100 * flow["threshold_share"]
    lines = ["## The flow pattern", "",
             f"**{flow['pattern']}** at the end of the run: the outlet's mean speed "
             f"{flow['outlet_speed']:.4g} m/s; at rest (|v| below {share:g}% of it) "
             f"{100 * flow['stagnant_share']:.1f}% of the hopper's volume"]
    if flow["stagnant_y"]:
        lines[-1] += (f", between y = {flow['stagnant_y'][0]:.3f} and "
                      f"{flow['stagnant_y'][1]:.3f} m")
    lines[-1] += (f"; the hopper wall slides along {100 * flow['wall_sliding_share']:.1f}% of "
                  f"its length (the {100 * flow['corner_share']:g}% next to each of its corners "
                  "left out)")
    if flow["wall_stuck_y"]:
        lines[-1] += (f", stuck between y = {flow['wall_stuck_y'][0]:.3f} and "
                      f"{flow['wall_stuck_y'][1]:.3f} m")
    lines[-1] += ". Mass flow: the wall slides along its whole length and nothing in the "
    lines[-1] += "hopper is at rest; anything else is funnel flow."
    return "\n".join(lines + [""])


def _offset_note(g) -> str:
    """An eccentric plane outlet: EN 1991-4's curves are the concentric silo's, and each
    height's computed value the mean of two walls that differ (per side:
    benchmarks/eccentric_discharge.py, docs/eccentric-discharge.md)."""
    left, right = g.wall_angles
    return (f" offset by {g.outlet_offset:g} m (hopper walls at {left:.1f} and {right:.1f} "
            "deg; EN's curves are the concentric silo's, the computed ones the mean of the "
            "two sides)")


def _kpa(value: float) -> str:
    return f"{value / 1e3:.2f}" if math.isfinite(value) else "-"


def _ratio(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else "-"


def applies(scene) -> bool:
    """A report needs the bin-hopper's dimensions (Scene.silo_geometry: the [geometry]
    table's, or those a polygon's role-tagged edges draw; not a mesh file's or script's),
    a boundary with the bin wall's role and one with the hopper wall's, and phi > 0."""
    return (scene.silo_geometry() is not None
            and all(scene.boundary_with_role(role) for role in (BIN_WALL, HOPPER_WALL))
            and scene.material.phi > 0)

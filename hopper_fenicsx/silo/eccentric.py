"""EN 1991-4's large eccentric discharge from a circular silo (5.2.4.3): a flow channel of
radius r_c against the wall carries the flow; on the arc where it touches the wall the
pressure drops to the channel's own Janssen value p_hce, beside it rises to
p_hae = 2 p_hf - p_hce, and the static solid elsewhere keeps the filling pressure p_hf.

The channel's centre sits at e_c = r (eta (1 - G) + (1 - eta) sqrt(1 - G)) from the axis,
G = r_c / r, eta = mu_w / tan(phi_i); EN takes three channels, G = 0.25, 0.4 and 0.6. The
channel's wall arc, its arc against the static solid and its area are those of two
intersecting circles, computed here from the geometry. The channel's vertical balance
(the wall's friction mu_w p_h on the wall arc, the solid's tan(phi_i) p_h on the other)
gives p_hce = p_hco (1 - exp(-z / z_oc)), z_oc = A_c / (K (mu_w U_wc + tan(phi_i) U_sc)),
p_hco = gamma K z_oc. Pure NumPy; a run's circumferential profiles are read against it in
silo.eccentric_check. What EN 1991-4 is taken to say: docs/eccentric-discharge.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopper_fenicsx.silo import references

CHANNEL_SHARES = (0.25, 0.4, 0.6)  # r_c / r: EN 1991-4's three flow channels


@dataclass(frozen=True)
class FlowChannel:
    """A flow channel of radius r_c, its centre e_c from the axis of a bin of radius r
    (lengths in m, angles in radians)."""
    r: float
    r_c: float
    e_c: float

    @property
    def chord_x(self) -> float:
        """Where the wall circle and the channel's circle cross, along the line of centres."""
        return (self.e_c ** 2 + self.r ** 2 - self.r_c ** 2) / (2.0 * self.e_c)

    @property
    def theta_c(self) -> float:
        """Half the wall contact arc's angle, seen from the axis."""
        return math.acos(np.clip(self.chord_x / self.r, -1.0, 1.0))

    @property
    def beta(self) -> float:
        """Half the angle of the channel's arc inside the bin, seen from its centre."""
        return math.acos(np.clip((self.e_c - self.chord_x) / self.r_c, -1.0, 1.0))

    @property
    def wall_arc(self) -> float:
        """U_wc: the length of wall the channel touches, m."""
        return 2.0 * self.theta_c * self.r

    @property
    def solid_arc(self) -> float:
        """U_sc: the length of the channel's boundary against the static solid, m."""
        return 2.0 * self.beta * self.r_c

    @property
    def area(self) -> float:
        """A_c: the channel's cross-section inside the bin (the two circles' lens), m^2:
        the wall circle's segment beyond the chord and the channel circle's on this side."""
        d_wall, d_channel = self.chord_x, self.e_c - self.chord_x
        half_chord = self.r * math.sin(self.theta_c)
        return (self.r ** 2 * self.theta_c - d_wall * half_chord
                + self.r_c ** 2 * self.beta - d_channel * half_chord)


def flow_channel(radius: float, share: float, mu_w: float, phi_deg: float) -> FlowChannel:
    """EN's channel of radius share * radius in a bin of `radius` (see the module)."""
    if not 0.0 < share < 1.0:
        raise ValueError(f"the channel's share of the radius must lie in (0, 1), got {share!r}")
    eta = min(1.0, mu_w / math.tan(math.radians(phi_deg)))
    G = share
    e_c = radius * (eta * (1.0 - G) + (1.0 - eta) * math.sqrt(1.0 - G))
    return FlowChannel(radius, share * radius, e_c)


def channel_pressures(depth, channel: FlowChannel, rho: float, g: float, mu_w: float,
                      phi_deg: float, K: float) -> dict:
    """The horizontal wall pressures at `depth` below the fill surface (Pa): p_hf
    (Janssen's filling pressure, A/U = r/2), p_hce (in the channel) and p_hae (beside it)."""
    depth = np.asarray(depth, dtype=float)
    p_hf = references.janssen_pressure(depth, rho, g, 0.5 * channel.r, mu_w, K)
    resisting = mu_w * channel.wall_arc + math.tan(math.radians(phi_deg)) * channel.solid_arc
    z_oc = channel.area / (K * resisting)
    p_hce = rho * g * K * z_oc * (1.0 - np.exp(-depth / z_oc))
    return {"p_hf": p_hf, "p_hce": p_hce, "p_hae": 2.0 * p_hf - p_hce}

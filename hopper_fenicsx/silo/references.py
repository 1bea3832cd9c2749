"""Closed forms a silo engineer checks a result against (DESIGN.md section 7)."""
from __future__ import annotations

import math

import numpy as np


def janssen_pressure(depth, rho: float, g: float, hydraulic_radius: float, mu_w: float,
                     K: float, surcharge: float = 0.0):
    """Janssen's horizontal wall pressure at `depth` below the fill surface (Pa); a
    `surcharge` q (a vertical pressure on the surface) decays as K q exp(-z / z0)."""
    depth = np.asarray(depth, dtype=float)
    if mu_w == 0:
        return K * (rho * g * depth + surcharge)
    z0 = hydraulic_radius / (K * mu_w)
    decay = np.exp(-depth / z0)
    return rho * g * hydraulic_radius / mu_w * (1.0 - decay) + K * surcharge * decay


def discharge_hopper_factor(phi_deg: float, mu_w: float, beta_deg: float) -> float:
    """EN 1991-4 F_e: hopper normal pressure over mean vertical stress, at discharge."""
    phi, beta = math.radians(phi_deg), math.radians(beta_deg)
    phi_w = math.atan(mu_w)
    eps = phi_w + math.asin(min(1.0, math.sin(phi_w) / math.sin(phi)))
    return (1 + math.sin(phi) * math.cos(eps)) / (1 - math.sin(phi) * math.cos(2 * beta + eps))


def filling_hopper_factor(mu_w: float, beta_deg: float) -> float:
    """EN 1991-4 F_f for filling."""
    return 1 - 0.2 / (1 + math.tan(math.radians(beta_deg)) / mu_w)


def hopper_wall_pressure(height_above_apex, hopper_height: float, rho: float, g: float,
                         mu_w: float, beta_deg: float, p_vft: float, F: float,
                         S: float = 1.0):
    """EN 1991-4 section 6.3 normal pressure on the hopper wall (Walker slice balance)."""
    x = np.asarray(height_above_apex, dtype=float) / hopper_height
    n = S * (F * (1 + mu_w / math.tan(math.radians(beta_deg))) - 1)
    gamma = rho * g
    if abs(n - 1) < 1e-12:
        p_v = gamma * hopper_height * (-x * np.log(np.maximum(x, 1e-300))) + p_vft * x
    else:
        p_v = gamma * hopper_height / (n - 1) * (x - x ** n) + p_vft * x ** n
    return F * p_v


# --- helpers for the hopper reference curves (DESIGN.md section 7) --------------------------
def en1991_lateral_pressure_ratio(phi_deg: float) -> float:
    """EN 1991-4 lateral pressure ratio K = 1.1 (1 - sin phi) (0.55 at phi = 30 deg)."""
    return 1.1 * (1.0 - math.sin(math.radians(phi_deg)))


def janssen_vertical_stress(depth, rho: float, g: float, hydraulic_radius: float,
                            mu_w: float, K: float):
    """Janssen's mean vertical stress p_v = p_h / K at `depth` below the fill surface (Pa)."""
    return janssen_pressure(depth, rho, g, hydraulic_radius, mu_w, K) / K


def discharge_hopper_angle(phi_deg: float, mu_w: float) -> float:
    """EN 1991-4 angle eps = phi_w + asin(sin phi_w / sin phi), in degrees (69.8 at 30/0.4)."""
    phi, phi_w = math.radians(phi_deg), math.atan(mu_w)
    return math.degrees(phi_w + math.asin(min(1.0, math.sin(phi_w) / math.sin(phi))))


def hopper_exponent(F: float, mu_w: float, beta_deg: float, S: float = 1.0) -> float:
    """Slice-balance exponent n = S (F (1 + mu_w cot beta) - 1); S = 1 plane, 2 cone."""
    return S * (F * (1.0 + mu_w / math.tan(math.radians(beta_deg))) - 1.0)


def hopper_apex_height(bin_width: float, outlet_width: float, half_angle_deg: float) -> float:
    """h_h: height from the (virtual) apex of the converging walls to the transition.

    The walls of a plane hopper of half-angle beta run from the transition (half-width
    B/2) down to the outlet (half-width b/2); extended, they meet on the axis at
    (B/2) / tan(beta) below the transition, i.e. (b/2) / tan(beta) below the outlet.
    `outlet_width` does not change h_h; it is taken to check that b < B.
    """
    if not 0.0 <= outlet_width < bin_width:
        raise ValueError(f"outlet width {outlet_width!r} must lie in [0, bin width {bin_width!r})")
    if not 0.0 < half_angle_deg < 90.0:
        raise ValueError(f"hopper half-angle {half_angle_deg!r} must lie in (0, 90) degrees")
    return 0.5 * bin_width / math.tan(math.radians(half_angle_deg))


def hopper_reference_pressures(y, *, bin_width: float, outlet_width: float, half_angle: float,
                               fill_height: float, rho: float, g: float, phi: float,
                               mu_w_bin: float, mu_w_hopper: float, K: float,
                               S: float = 1.0, hydraulic_radius: float | None = None) -> dict:
    """EN 1991-4 section 6.3 hopper-wall normal pressures (Pa) at heights `y` above the outlet.

    Plane bin-hopper (S = 1; S = 2 for a cone): the bin of width B holds `fill_height` of
    material above the transition; p_vft is Janssen's vertical stress there
    (R = `hydraulic_radius`, B/2 by default; mu_w = mu_w_bin, lateral pressure ratio K).
    The hopper pressure
    `hopper_wall_pressure` is evaluated at x = y + (h_h - H) above the virtual apex, with
    h_h = `hopper_apex_height` and H = (B - b) / (2 tan beta) the hopper's height.

    Returns {"filling": F_f p_v, "discharge": F_e p_v} (arrays like `y`; NaN for y
    outside [0, H]).
    """
    if phi <= 0.0:
        raise ValueError("the EN 1991-4 discharge factor needs a friction angle phi > 0")
    y = np.asarray(y, dtype=float)
    h_h = hopper_apex_height(bin_width, outlet_width, half_angle)
    H = 0.5 * (bin_width - outlet_width) / math.tan(math.radians(half_angle))
    R = 0.5 * bin_width if hydraulic_radius is None else hydraulic_radius
    p_vft = float(janssen_vertical_stress(fill_height, rho, g, R, mu_w_bin, K))
    factors = {
        "filling": 1.0 if mu_w_hopper == 0 else filling_hopper_factor(mu_w_hopper, half_angle),
        "discharge": discharge_hopper_factor(phi, mu_w_hopper, half_angle),
    }
    inside = (y >= -1e-12 * H) & (y <= H * (1 + 1e-12))
    x = np.clip(y + (h_h - H), 0.0, h_h)
    out = {}
    for name, F in factors.items():
        p = np.asarray(hopper_wall_pressure(x, h_h, rho, g, mu_w_hopper, half_angle, p_vft, F,
                                            S=S), dtype=float)
        out[name] = np.where(inside, p, np.nan)
    return out


def jenike_conical_bound(mu_w, delta_deg: float):
    """The steepest-wall limit of mass flow in a conical hopper: Jenike's bound in Arnold and
    McLean's closed form, beta_c = (180 deg - acos((1 - sin delta) / (2 sin delta))) / 2 -
    phi_w (phi_w = atan mu_w, delta the effective angle of internal friction), in degrees;
    0 where no half-angle gives mass flow."""
    delta = math.radians(delta_deg)
    ratio = (1.0 - math.sin(delta)) / (2.0 * math.sin(delta))
    apex = 0.5 * (180.0 - math.degrees(math.acos(min(1.0, ratio))))
    return np.maximum(apex - np.degrees(np.arctan(np.asarray(mu_w, dtype=float))), 0.0)

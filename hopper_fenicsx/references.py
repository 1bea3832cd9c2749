"""Closed forms a silo engineer checks a result against (DESIGN.md section 7)."""
from __future__ import annotations

import math

import numpy as np


def janssen_pressure(depth, rho: float, g: float, hydraulic_radius: float, mu_w: float,
                     K: float):
    """Janssen's horizontal wall pressure at `depth` below the fill surface (Pa)."""
    depth = np.asarray(depth, dtype=float)
    if mu_w == 0:
        return K * rho * g * depth
    z0 = hydraulic_radius / (K * mu_w)
    return rho * g * hydraulic_radius / mu_w * (1.0 - np.exp(-depth / z0))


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

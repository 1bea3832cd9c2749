"""The scene's shared checks: one-line errors naming the field, and the magnitudes every
physical input stays within so that the constants the forms derive from it stay finite."""
from __future__ import annotations

import math

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.scene.expressions import constant_or_parse


def _require(condition: bool, field_name: str, message: str) -> None:
    if not condition:
        raise SceneError(field_name, message)


# The range of each physical input (SI units). A scene outside them is no silo: the bounds
# are orders of magnitude beyond any granular material, wall or load, and they keep every
# constant derived from them finite. The forms inline those constants (2 mu, the dashpot's
# ratio * E * dt, penalty * E / h, rho / dt, ...) into generated C, where an overflow to
# inf does not compile, and the solver's scales (the fill's weight, the wall stiffness)
# must neither overflow nor vanish. Lower bounds belong to inputs that are divided by.
RANGES = {
    "material.rho": (1e-2, 1e7),  # kg/m3 (the stability atlas loads 1.6e5)
    "material.E": (1.0, 1e13),  # Pa
    "material.c": (0.0, 1e14),  # Pa (1e12: a Mohr-Coulomb fill that never yields)
    "material.viscosity": (0.0, 1e15),  # Pa s
    "loading.gravity": (0.0, 1e6),  # m/s2
    "loading.ramp_time": (0.0, 1e9),  # s
    "time.dt": (1e-9, 1e6),  # s
    "time.t_end": (1e-9, 1e9),  # s
    "time.max_cfl": (0.0, 1e3),
    "solver.penalty": (1e-6, 1e8),
    "solver.rtol": (1e-300, 1.0),
    "solver.atol": (1e-300, 1e6),
    "solver.divergence_factor": (1.0, 1e100),
    "friction.mu_w": (0.0, 100.0),
    # A prescribed velocity (m/s) and a traction (Pa) given as numbers.
    "velocity": (-1e3, 1e3),
    "traction": (-1e12, 1e12),
}




def _within(value: float, key: str, field_name: str, what: str = "", unit: str = "") -> None:
    """SceneError unless RANGES[key]'s low <= value <= high."""
    low, high = RANGES[key]
    _require(low <= value <= high, field_name, f"{what + ' ' if what else ''}must lie in "
             f"[{low:g}, {high:g}]{' ' + unit if unit else ''}, got {value!r}")


def _prescribed(value, variables: tuple, where: str, key: str) -> None:
    """A prescribed value: a number or an expression; a constant one (a number, or text
    such as "1e4 * 2") must be finite and within RANGES[key]."""
    expression = constant_or_parse(value, variables, where)
    if expression.is_constant:
        number = float(expression.value())
        _require(math.isfinite(number), where, f"{value!r} is not finite")
        _within(number, key, where, unit={"velocity": "m/s", "traction": "Pa"}[key])



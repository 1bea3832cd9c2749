"""The boundary kinds of [boundaries.NAME]: rigid, velocity, traction, slip, symmetry and
friction, each a frozen dataclass, and their checks."""
from __future__ import annotations

import typing
from dataclasses import dataclass

from hopper_fenicsx.errors import key_field
from hopper_fenicsx.scene.checks import _prescribed, _require, _within
from hopper_fenicsx.scene.geometry import (
    NO_ROLE,
    ROLES,
)


# --- boundary kinds -----------------------------------------------------------------------
@dataclass(frozen=True)
class Rigid:
    """v = 0 (a closed gate, a clamped wall)."""
    FIELD_DOC = {"kind": ('"rigid"', "v = 0 (a closed gate, a clamped wall)")}
    kind: str = "rigid"
    role: str = ""  # what it is to the silo (ROLES); "": its name's, if a role's


@dataclass(frozen=True)
class Velocity:
    """Prescribed velocity; each component a number or an expression in t, x, y."""
    FIELD_DOC = {
        "value": ("[vx, vy], numbers or expressions in t, x, y", "the prescribed velocity, m/s"),
        "kind": ('"velocity"', "a prescribed velocity"),
    }
    value: tuple = (0.0, 0.0)
    kind: str = "velocity"
    role: str = ""  # what it is to the silo (ROLES); "": its name's, if a role's


@dataclass(frozen=True)
class Traction:
    """Prescribed traction: a normal pressure (compressive positive) plus a vector; each a
    number or an expression in t, x, y (a ramped load: "1e4 * min(t / 0.5, 1)")."""
    FIELD_DOC = {
        "pressure": ("a number or an expression in t, x, y", "normal pressure, compressive "
                     "positive, Pa"),
        "vector": ("[tx, ty], numbers or expressions in t, x, y", "traction added to the "
                   "pressure's, Pa"),
        "kind": ('"traction"', "a prescribed traction t = -p n + vector (0: a free surface)"),
    }
    pressure: float | str = 0.0
    vector: tuple = (0.0, 0.0)
    kind: str = "traction"
    role: str = ""  # what it is to the silo (ROLES); "": its name's, if a role's


@dataclass(frozen=True)
class Slip:
    """v.n = v_w without friction. `normal_velocity` v_w: the wall's own speed along its
    outward normal (positive: it moves away from the material, like a retaining wall
    yielding; negative: a piston), a number or an expression in t."""
    FIELD_DOC = {
        "normal_velocity": ("a number or an expression in t", "the wall's speed v_w along its "
                            "outward normal, m/s (positive: away from the material)"),
        "kind": ('"slip"', "v.n = v_w, no friction"),
    }
    normal_velocity: float | str = 0.0
    kind: str = "slip"
    role: str = ""  # what it is to the silo (ROLES); "": its name's, if a role's


@dataclass(frozen=True)
class Symmetry:
    """A symmetry line of a half model: v.n = 0 without friction."""
    FIELD_DOC = {"kind": ('"symmetry"', "a symmetry line (or a round silo's axis): v.n = 0, "
                                      "no friction")}
    kind: str = "symmetry"
    role: str = ""  # what it is to the silo (ROLES); "": its name's, if a role's


@dataclass(frozen=True)
class Friction:
    """v.n = v_w with Coulomb friction, |t_t| <= mu_w p_n (v_w as for `slip`)."""
    FIELD_DOC = {
        "mu_w": (">= 0 (0: built as a slip wall)", "wall friction coefficient: |t_t| <= mu_w p_n"),
        "normal_velocity": ("a number or an expression in t", "the wall's speed v_w along its "
                            "outward normal, m/s (positive: away from the material)"),
        "kind": ('"friction"', "v.n = v_w with Coulomb friction"),
    }
    mu_w: float = 0.4
    normal_velocity: float | str = 0.0
    kind: str = "friction"
    role: str = ""  # what it is to the silo (ROLES); "": its name's, if a role's


BOUNDARY_KINDS = {cls.kind: cls for cls in (Rigid, Velocity, Traction, Slip, Symmetry, Friction)}
for _kind in BOUNDARY_KINDS.values():  # every kind takes a role (Scene.roles)
    _kind.FIELD_DOC["role"] = (
        ", ".join(f'"{role}"' for role in ROLES) + f', "{NO_ROLE}"; "": the name\'s',
        "what the boundary is to the silo, whatever its name: the design report, Figs. 3-4, "
        "history.csv's discharge_rate (the outlet's) and inflow_rate (the top's) and the "
        "flow pattern find the walls by role. Unset, a boundary named after a role has it; "
        "one role a boundary. The bin-hopper's boundaries have their names' roles, which a "
        "role key may only repeat")
BoundarySpec = typing.Union[Rigid, Velocity, Traction, Slip, Symmetry, Friction]


def _validate_boundary(name: str, spec) -> None:
    where = key_field("boundaries", name)
    _require(spec.role in ROLES + (NO_ROLE, ""), f"{where}.role",
             f"'{spec.role}' is not one of {', '.join(ROLES + (NO_ROLE,))}")
    if isinstance(spec, Friction):
        _require(spec.mu_w >= 0, f"{where}.mu_w", f"wall friction must be >= 0, got {spec.mu_w}")
        _within(spec.mu_w, "friction.mu_w", f"{where}.mu_w", "wall friction")
    if isinstance(spec, Velocity):
        _require(len(spec.value) == 2, f"{where}.value", "needs two components [vx, vy]")
        for v in spec.value:
            _prescribed(v, ("t", "x", "y"), f"{where}.value", "velocity")
    if isinstance(spec, (Slip, Friction)):
        _prescribed(spec.normal_velocity, ("t",), f"{where}.normal_velocity", "velocity")
    if isinstance(spec, Traction):
        _require(len(spec.vector) == 2, f"{where}.vector", "needs two components [tx, ty]")
        _prescribed(spec.pressure, ("t", "x", "y"), f"{where}.pressure", "traction")
        for v in spec.vector:
            _prescribed(v, ("t", "x", "y"), f"{where}.vector", "traction")



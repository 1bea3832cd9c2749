"""What a material and a rate law give the rest of the code, and the registries that map a
scene's `material.model` and `material.viscous` to them.

A material is the rate-independent part of the stress (elastic, Mohr-Coulomb): it keeps the
stress history at the quadrature points and states the trial stress the residual assembles.
A rate law is the rate-dependent part added to it (the paper's Newtonian 2 mu dev d, or
the mu(I) excess over Mohr-Coulomb, docs/mu-i.md). Adding
one is one file in this folder and one line in a registry below. Entries are "module:Class"
strings, imported on use, so a scene is checked without UFL or dolfinx.
"""
from __future__ import annotations

import importlib
from typing import Protocol

from hopper_fenicsx.errors import SceneError

MATERIALS = {
    "elastic": "hopper_fenicsx.materials.elastic:ElasticMaterial",
    "mohr_coulomb": "hopper_fenicsx.materials.mohr_coulomb:MohrCoulombMaterial",
}
RATE_LAWS = {
    "newtonian": "hopper_fenicsx.materials.newtonian:Newtonian",
    "mu_i": "hopper_fenicsx.materials.mu_i:MuI",
}


class FormContext(Protocol):
    """What a material may use of the forms (model.forms.FormContext implements it)."""
    Q: object  # the stress history's quadrature space (4 values a point; 6 in 3-D)
    v: object  # the unknown velocity
    v_n: object  # the committed velocity
    stress_n: object  # the committed stress history
    stress_base: object  # what a step starts from: stress_n, or BDF2's two-level base
    dt: object  # the step length the increments use (a Constant; BDF2: its dt_eff)
    points: object  # the reference quadrature points of the history
    w: object  # the test function
    dx: object  # the cell measure (r-weighted in an axisymmetric scene)
    volumetric: str  # "full", or "cell_mean": B-bar (solver.volumetric, model.volumetric)
    point_cells: object  # (cells, points a cell): each cell's history point indices
    point_weights: object  # the history rule's weights, summing to 1

    def strain_vector(self, v): ...
    def stress_power(self, s, w): ...
    def point_space(self, size: int): ...
    def function(self, space, name: str | None = None): ...
    def point_expression(self, expression): ...
    def point_values(self, expression, space=None): ...
    def interpolate_points(self, function, expression) -> None: ...


class Material(Protocol):
    """The rate-independent stress: its history, its trial stress and its step hooks."""
    needs_return_map: bool  # whether update() does point work on every residual
    start: object  # the step's start state s* (a quadrature function)

    @staticmethod
    def check(spec) -> None: """Raise SceneError naming the field out of range."""
    @staticmethod
    def pruning(spec) -> tuple[bool, str]: """(needs plasticity, the reason)."""

    def stress(self, ctx):
        """The trial stress s^{n+1}(v) the residual's "stress" term assembles (UFL)."""
    def stress_jacobian(self, ctx, trial, preconditioner: bool = False):
        """Its block of the Jacobian, or None when the stress is UFL in v."""
    def begin_step(self) -> None: """s* from the committed history."""
    def update(self) -> None: """The trial stress on the current iterate (residual)."""
    def update_tangent(self) -> None: """The tangent where the Jacobian is assembled."""
    def commit(self) -> None: """The converged step's stress becomes the history."""
    def show_committed(self) -> None: """The trial stress at dt = 0 is the committed one."""
    def load_state(self, other) -> None: """Take over another's internal variables."""
    def output_fields(self) -> dict: """Name -> quadrature function, written and saved."""


class RateLaw(Protocol):
    """The rate-dependent stress added to the material's (a UFL function of v)."""
    what: str  # what its term consists of (pruning, --explain)
    active: bool  # whether the scene needs it (its coefficient is not zero)
    reason: str  # the scene's field that decides it
    floor_viscosity: float  # the least viscosity it gives anywhere (Pa s)

    @staticmethod
    def check(spec) -> None: """Raise SceneError naming the field out of range."""
    def __init__(self, spec, unit: bool = False): """`unit`: at coefficient 1 (prune=False)."""
    def stress(self, ctx, v): """Its stress of v, a UFL state vector (4; 6 in 3-D)."""


def _resolve(entry):
    if isinstance(entry, str):
        module, name = entry.split(":")
        return getattr(importlib.import_module(module), name)
    return entry


def material_class(name: str):
    if name not in MATERIALS:
        raise SceneError("material.model", f"'{name}' is not one of {', '.join(MATERIALS)}")
    return _resolve(MATERIALS[name])


def rate_law_class(name: str):
    if name not in RATE_LAWS:
        raise SceneError("material.viscous", f"'{name}' is not one of {', '.join(RATE_LAWS)}")
    return _resolve(RATE_LAWS[name])


def check(spec) -> None:
    """The material spec against its model and its rate law: one owner of each range. The
    strength parameters are checked whatever the model (the design check reads phi, and an
    elastic material kept in with prune=False runs as Mohr-Coulomb)."""
    material_class(spec.model).check(spec)
    material_class("mohr_coulomb").check(spec)
    rate_law_class(spec.viscous).check(spec)


def rate_law_for(spec, unit: bool = False) -> RateLaw:
    return rate_law_class(spec.viscous)(spec, unit=unit)

"""Boundary kinds: each a small object that contributes its own terms, conditions and history
(`boundary_base.Boundary`): supports (rigid, prescribed velocity, the axis of an
axisymmetric section) and tractions here, the walls in `model.walls`; `make_boundary` maps
a scene's boundary spec to its kind.
"""
from __future__ import annotations

import dolfinx.fem
import numpy as np
import ufl
from petsc4py import PETSc

from hopper_fenicsx.model import pruning
from hopper_fenicsx.model.boundary_base import Boundary, _boundary_dofs, _facets  # noqa: F401
from hopper_fenicsx.model.forms import FormContext
from hopper_fenicsx.model.walls import FrictionWall, SlipWall
from hopper_fenicsx.scene import boundary_kinds as scene_mod
from hopper_fenicsx.scene.expressions import constant_or_parse


class RigidBoundary(Boundary):
    def __init__(self, name, spec, ctx):
        super().__init__(name, spec, ctx)
        self.value = dolfinx.fem.Function(ctx.V)
        dofs = _boundary_dofs(ctx, name)
        self._bc = dolfinx.fem.dirichletbc(self.value, dofs)
        self.support_nodes = dofs[dofs < ctx.V.dofmap.index_map.size_local]  # owned

    def dirichlet(self):
        return [self._bc]


class VelocityBoundary(RigidBoundary):
    """Prescribed velocity; each component a number or an expression in t, x, y (parsed by
    the whitelist of `expressions.py`: a scene is data, never code)."""

    def __init__(self, name, spec, ctx):
        super().__init__(name, spec, ctx)
        self._components = [constant_or_parse(c, ("t", "x", "y"), f"boundaries.{name}.value")
                            for c in spec.value]

    def update(self, t):
        def values(X):
            return np.vstack([np.broadcast_to(c.numpy(t=t, x=X[0], y=X[1]), X[0].shape)
                              for c in self._components])
        self.value.interpolate(values)


class AxisBoundary(Boundary):
    """The axis of an axisymmetric section: v_r = 0, imposed on the nodes. A penalty wall
    would not hold it: its integral carries the weight r, zero on the axis. The axis
    carries no reaction of its own (its radial forces cancel around the circumference)."""

    def __init__(self, name, spec, ctx):
        super().__init__(name, spec, ctx)
        radial = ctx.V.sub(0)
        dofs = dolfinx.fem.locate_dofs_topological(radial, 1, _facets(ctx, name))
        self._bc = dolfinx.fem.dirichletbc(PETSc.ScalarType(0.0), dofs, radial)

    def dirichlet(self):
        return [self._bc]


class TractionBoundary(Boundary):
    """t = -p n + vector; the pressure and each component a number or an expression in
    t, x, y, so that a load can be ramped (t is the end of the current step)."""

    def __init__(self, name, spec, ctx, keep: bool = True):
        """`keep`: build the term although the traction is zero (prune=False)."""
        super().__init__(name, spec, ctx)
        self.keep = keep
        where = f"boundaries.{name}"
        self._pressure = constant_or_parse(spec.pressure, ("t", "x", "y"), f"{where}.pressure")
        self._vector = [constant_or_parse(c, ("t", "x", "y"), f"{where}.vector")
                        for c in spec.vector]

    def traction(self):
        X = ufl.SpatialCoordinate(self.ctx.mesh)
        symbols = {"t": self.ctx.time, "x": X[0], "y": X[1]}
        vector = ufl.as_vector([e.ufl(**symbols) for e in self._vector])
        return vector - self._pressure.ufl(**symbols) * self.ctx.normal

    def terms(self):
        if not self.keep:
            return {}  # traction-free: nothing to assemble (pruning.traction_is_free)
        traction = self.traction()
        if pruning.traction_is_free(self.spec):  # kept at zero: a weight UFL cannot fold
            traction = self.ctx.constant(0.0) * self.ctx.normal
        return {f"traction:{self.name}":
                -ufl.dot(traction, self.ctx.w) * self.ctx.ds(self.name)}


def make_boundary(name: str, spec, ctx: FormContext, penalty: float, plan,
                  stick_penalty: float | None = None) -> Boundary:
    """The boundary of `spec`, with what `plan` (pruning.plan) keeps of it: a friction wall
    without friction is a slip wall, a traction-free boundary assembles nothing. The walls'
    normal stiffness is penalty * E / h, a friction wall's tangential stick stiffness
    stick_penalty * E / h (penalty's when None)."""
    if isinstance(spec, scene_mod.Rigid):
        return RigidBoundary(name, spec, ctx)
    if isinstance(spec, scene_mod.Velocity):
        return VelocityBoundary(name, spec, ctx)
    if isinstance(spec, scene_mod.Traction):
        return TractionBoundary(name, spec, ctx, keep=plan.keeps(f"traction:{name}"))
    if isinstance(spec, scene_mod.Friction) and plan.keeps(f"friction:{name}"):
        return FrictionWall(name, spec, ctx, penalty,
                            penalty if stick_penalty is None else stick_penalty)
    if isinstance(spec, scene_mod.Friction):
        return SlipWall(name, spec, ctx, penalty)
    if isinstance(spec, scene_mod.Symmetry) and ctx.axisymmetric:
        return AxisBoundary(name, spec, ctx)
    if isinstance(spec, (scene_mod.Slip, scene_mod.Symmetry)):
        return SlipWall(name, spec, ctx, penalty)
    raise TypeError(f"no boundary kind for {spec!r}")

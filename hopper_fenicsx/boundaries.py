"""Boundary kinds: each a small object that contributes its own terms, conditions and history.

Wall treatment (`slip`, `symmetry`, `friction`): penalty on the accumulated normal
displacement and an elastic-stick / Coulomb-slip return on the tangential traction.

- Normal: the wall pressure is `p_n = k (u + dt v).n`, with u the accumulated displacement and
  k = penalty * E / h. Because it acts on the displacement and not on the velocity, a fill at
  rest keeps its wall pressure; the constraint error is `u.n = p_n / k` (about 1e-7 m for the
  default fill), and `v.n` vanishes at rest.
- Tangential: the committed friction traction `lambda` (a nodal history on the wall) is the
  stick predictor; over the step the trial traction is `P lambda - k dt P v` (P the tangential
  projector) and the returned traction is its Coulomb projection onto `|t_t| <= mu_w max(p_n, 0)`.
  A stuck wall carries any tangential load below the limit without moving (no creep); a
  sliding wall carries exactly `mu_w p_n`. This is the return map of an elastic-perfectly
  plastic interface with stick stiffness k, the same structure as the bulk plasticity.
The weak form uses the facet normal at the quadrature points; the history and the reported
wall stations use the nodes (the P_k dofs on the wall) with the wall's own nodal normal, so
the friction law holds exactly at every reported station.
"""
from __future__ import annotations

import dolfinx.fem
import numpy as np
import ufl
from petsc4py import PETSc

from . import scene as scene_mod
from .forms import FormContext


def _facets(ctx: FormContext, name: str) -> np.ndarray:
    tags = ctx.facet_tags
    return tags.indices[tags.values == ctx.boundary_ids[name]]


def _boundary_dofs(ctx: FormContext, name: str) -> np.ndarray:
    """Block (node) indices of V on the named boundary, owned and ghost."""
    return dolfinx.fem.locate_dofs_topological(ctx.V, 1, _facets(ctx, name))


class Boundary:
    """A named part of the boundary. The base contributes nothing (traction-free)."""

    reports_wall_pressure = False

    def __init__(self, name: str, spec, ctx: FormContext):
        self.name, self.spec, self.ctx = name, spec, ctx

    def terms(self) -> dict:
        return {}

    def dirichlet(self) -> list:
        return []

    def update(self, t: float) -> None:
        """Set time-dependent data for the step ending at t."""

    def commit(self) -> None:
        """Take the converged step's boundary state as history."""

    def state(self) -> dict:
        """The history this boundary carries between steps (arrays, by name)."""
        return {}

    def load_state(self, state: dict) -> None:
        """Start from `state` (another run's boundary of the same kind on the same mesh)."""

    def traction(self):
        """The traction (UFL vector) this boundary exerts on the material, if it has one."""
        return None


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
    """Prescribed velocity; each component a number or an expression in t, x, y."""

    def __init__(self, name, spec, ctx):
        super().__init__(name, spec, ctx)
        self._components = [self._compile(c, i) for i, c in enumerate(spec.value)]

    def _compile(self, component, index):
        if not isinstance(component, str):
            return lambda t, x, y, c=float(component): np.full_like(x, c)
        namespace = {k: getattr(np, k) for k in ("sin", "cos", "exp", "sqrt", "pi", "tanh",
                                                 "minimum", "maximum", "abs")}
        try:
            code = compile(component, f"boundaries.{self.name}.value", "eval")
        except SyntaxError as err:
            raise scene_mod.SceneError(f"boundaries.{self.name}.value",
                                       f"component {index}: {err.msg}") from None
        return lambda t, x, y: np.broadcast_to(
            eval(code, namespace, {"t": t, "x": x, "y": y}), x.shape).astype(float)

    def update(self, t):
        self.value.interpolate(lambda X: np.vstack([f(t, X[0], X[1])
                                                    for f in self._components]))


class TractionBoundary(Boundary):
    def __init__(self, name, spec, ctx):
        super().__init__(name, spec, ctx)
        self._vector = ufl.as_vector([float(c) for c in spec.vector])

    def traction(self):
        t = self._vector
        if self.spec.pressure:
            t = t - self.spec.pressure * self.ctx.normal
        return t

    def terms(self):
        if not self.spec.pressure and not any(self.spec.vector):
            return {}  # traction-free: nothing to assemble
        return {f"traction:{self.name}":
                -ufl.dot(self.traction(), self.ctx.w) * self.ctx.ds(self.name)}


class SlipWall(Boundary):
    """v.n = 0 by a penalty on the accumulated normal displacement; no friction."""

    reports_wall_pressure = True

    def __init__(self, name, spec, ctx, penalty: float):
        super().__init__(name, spec, ctx)
        ds = ctx.ds(name)
        comm = ctx.mesh.comm
        length = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(1.0 * ds)))
        owned = ctx.mesh.topology.index_map(1).size_local
        count = comm.allreduce(int(np.sum(_facets(ctx, name) < owned)))
        self.facet_size = length / count
        self.length = length
        self.stiffness = ctx.constant(penalty * ctx.E / self.facet_size)
        self.nodal_normal = self._nodal_normal()
        dofs = _boundary_dofs(ctx, name)
        self.nodes = dofs[dofs < ctx.V.dofmap.index_map.size_local]  # owned wall nodes

    def _nodal_normal(self):
        """The wall's unit normal at its own nodes (zero elsewhere), from its facets only."""
        ctx = self.ctx
        ds = ctx.ds(self.name)
        w = ctx.w
        num = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(ufl.dot(ctx.normal, w) * ds))
        den = dolfinx.fem.petsc.assemble_vector(
            dolfinx.fem.form(ufl.dot(ufl.as_vector([1.0, 1.0]), w) * ds))
        for vec in (num, den):
            vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        normal = dolfinx.fem.Function(ctx.V)
        n_local = ctx.V.dofmap.index_map.size_local * 2
        values = np.zeros(n_local)
        on_wall = np.abs(den.array_r[:n_local]) > 0
        values[on_wall] = num.array_r[:n_local][on_wall] / den.array_r[:n_local][on_wall]
        values = values.reshape(-1, 2)
        norms = np.linalg.norm(values, axis=1)
        values[norms > 0] /= norms[norms > 0, None]
        normal.x.array[:n_local] = values.ravel()
        normal.x.scatter_forward()
        return normal

    def normal_pressure(self):
        """p_n at the quadrature points, compressive positive."""
        ctx = self.ctx
        return self.stiffness * ufl.dot(ctx.u + ctx.dt * ctx.v, ctx.normal)

    def traction(self):
        return -self.normal_pressure() * self.ctx.normal

    def terms(self):
        ctx = self.ctx
        return {f"wall_normal:{self.name}":
                self.normal_pressure() * ufl.dot(ctx.w, ctx.normal) * ctx.ds(self.name)}

    # --- nodal values for the wall stations ----------------------------------------------
    def _nodal(self, function):
        return function.x.array.reshape(-1, 2)[self.nodes]

    def station_values(self) -> dict:
        """Per owned wall node: coordinates, normal, p_n and wall-frame velocity."""
        n = self._nodal(self.nodal_normal)
        # Tangent pointing up the wall (down-wall friction on the material is negative).
        tangent = np.column_stack([-n[:, 1], n[:, 0]])
        flip = (tangent[:, 1] < 0) | ((tangent[:, 1] == 0) & (tangent[:, 0] < 0))
        tangent[flip] *= -1
        u, v = self._nodal(self.ctx.u), self._nodal(self.ctx.v)
        stiffness = float(self.stiffness.value)
        xyz = self.ctx.V.tabulate_dof_coordinates()[self.nodes]
        return {"x": xyz[:, 0], "y": xyz[:, 1], "normal": n, "tangent": tangent,
                "p_n": stiffness * np.einsum("ij,ij->i", u, n),
                "tau": np.zeros(len(self.nodes)), "slip": np.zeros(len(self.nodes), bool),
                "v_n": np.einsum("ij,ij->i", v, n), "v_t": np.einsum("ij,ij->i", v, tangent)}


class FrictionWall(SlipWall):
    """SlipWall plus Coulomb friction with an elastic-stick predictor (see module doc)."""

    def __init__(self, name, spec, ctx, penalty: float):
        super().__init__(name, spec, ctx, penalty)
        self.mu_w = spec.mu_w
        self.friction_history = dolfinx.fem.Function(ctx.V)  # committed t_t at the wall nodes
        self._slipping = np.zeros(len(self.nodes), bool)

    def friction_traction(self):
        """The returned tangential traction at the quadrature points (UFL)."""
        ctx = self.ctx
        n = ctx.normal
        history = self.friction_history

        def tangential(a):
            return a - ufl.dot(a, n) * n

        trial = tangential(history) - self.stiffness * ctx.dt * tangential(ctx.v)
        p_n = self.normal_pressure()
        # Written with ge() rather than max_value so that an unloaded wall (p_n = 0, as at the
        # start of filling) still linearises the friction's growth with the pressure.
        limit = self.mu_w * ufl.conditional(ufl.ge(p_n, 0.0), p_n, 0.0)
        # The floor keeps the slip branch's derivative finite where the trial vanishes.
        floor = (1e-12 * ctx.E) ** 2
        magnitude = ufl.sqrt(ufl.dot(trial, trial) + floor)
        # Where the trial vanishes the slip direction is undefined; there the friction is
        # zero in value, and its linearisation takes the direction that resists gravity.
        uphill = tangential(-ctx.gravity / ufl.sqrt(ufl.dot(ctx.gravity, ctx.gravity) + 1e-30))
        direction = ufl.conditional(ufl.gt(ufl.dot(trial, trial), floor),
                                    trial / magnitude, uphill)
        return ufl.conditional(ufl.gt(magnitude, limit), limit * direction, trial)

    def traction(self):
        return super().traction() + self.friction_traction()

    def terms(self):
        terms = super().terms()
        if self.mu_w > 0:
            terms[f"wall_friction:{self.name}"] = (
                -ufl.dot(self.friction_traction(), self.ctx.w) * self.ctx.ds(self.name))
        return terms

    def _nodal_return(self):
        """The friction return at the wall nodes, from the converged v and the history."""
        ctx = self.ctx
        n = self._nodal(self.nodal_normal)
        stiffness = float(self.stiffness.value)
        dt = float(ctx.dt.value)
        u, v = self._nodal(ctx.u), self._nodal(ctx.v)
        p_n = stiffness * np.einsum("ij,ij->i", u + dt * v, n)

        def tangential(a):
            return a - np.einsum("ij,ij->i", a, n)[:, None] * n

        trial = tangential(self._nodal(self.friction_history)) - stiffness * dt * tangential(v)
        limit = self.mu_w * np.maximum(p_n, 0.0)
        magnitude = np.linalg.norm(trial, axis=1)
        slipping = magnitude > limit
        scale = np.ones_like(magnitude)
        scale[slipping] = limit[slipping] / magnitude[slipping]
        return trial * scale[:, None], slipping

    def commit(self):
        """Called before the displacement is advanced: u still holds the start of the step."""
        returned, self._slipping = self._nodal_return()
        values = self.friction_history.x.array.reshape(-1, 2)
        values[:] = 0.0
        values[self.nodes] = returned
        self.friction_history.x.scatter_forward()

    def state(self):
        return {"friction_history": self.friction_history.x.array.copy(),
                "slipping": self._slipping.copy()}

    def load_state(self, state):
        if "friction_history" in state:
            self.friction_history.x.array[:] = state["friction_history"]
            self._slipping[:] = state["slipping"]

    def station_values(self):
        values = super().station_values()
        traction = self._nodal(self.friction_history)
        values["tau"] = np.einsum("ij,ij->i", traction, values["tangent"])
        values["slip"] = self._slipping.copy()
        return values


def make_boundary(name: str, spec, ctx: FormContext, penalty: float) -> Boundary:
    if isinstance(spec, scene_mod.Rigid):
        return RigidBoundary(name, spec, ctx)
    if isinstance(spec, scene_mod.Velocity):
        return VelocityBoundary(name, spec, ctx)
    if isinstance(spec, scene_mod.Traction):
        return TractionBoundary(name, spec, ctx)
    if isinstance(spec, scene_mod.Friction):
        return FrictionWall(name, spec, ctx, penalty)
    if isinstance(spec, (scene_mod.Slip, scene_mod.Symmetry)):
        return SlipWall(name, spec, ctx, penalty)
    raise TypeError(f"no boundary kind for {spec!r}")

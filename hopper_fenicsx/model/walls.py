"""The walls: a penalty k = penalty * E / h on the accumulated normal displacement (a
nodal history, so a fill at rest keeps its pressure) and an elastic-stick / Coulomb-slip
return of the tangential traction onto |t_t| <= mu_w p_n, the interface's own return map
(a disk in 3-D) with stick stiffness k_t = stick_penalty * E / h. The weak form integrates
at the facet's quadrature points; the history and the reported stations live at the
wall's nodes with their nodal normal. The wall treatment in full: docs/method.md, "The
wall treatment"; in 3-D, docs/three-d.md.
"""
from __future__ import annotations

import dolfinx.fem
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from hopper_fenicsx.model.boundary_base import Boundary, _boundary_dofs, _facet_dim, _facets, _gdim
from hopper_fenicsx.model.time_scheme import Levels
from hopper_fenicsx.model.wall_entries import NodalEntries, wall_entries
from hopper_fenicsx.scene.expressions import constant_or_parse


def up_the_wall(n: np.ndarray) -> np.ndarray:
    """Unit tangents pointing up the wall at nodes of unit normal n (N, gdim): the wall
    frame in which the stations report friction (down-wall friction on the material is
    negative). Plane: n turned a quarter, pointing up (+x on a horizontal wall). 3-D (z up):
    the vertical's projection onto the wall, the wall's meridian; +x projected on a
    horizontal wall."""
    if n.shape[1] == 2:
        tangent = np.column_stack([-n[:, 1], n[:, 0]])
        flip = (tangent[:, 1] < 0) | ((tangent[:, 1] == 0) & (tangent[:, 0] < 0))
        tangent[flip] *= -1
        return tangent
    up = np.zeros_like(n)
    up[:, 2] = 1.0
    tangent = up - n[:, 2:3] * n
    flat = np.linalg.norm(tangent, axis=1) < 1e-8
    tangent[flat] = np.array([1.0, 0.0, 0.0]) - n[flat, 0:1] * n[flat]
    norms = np.linalg.norm(tangent, axis=1)
    return tangent / np.where(norms > 0, norms, 1.0)[:, None]


# The plane faces a 3-D wall may have and still be plane-faced (SlipWall._is_curved): a
# box's, a pyramid's and an octagonal bin's, far below the dozens a round wall's facets face.
MAX_WALL_FACES = 12
# The most a curved wall's facet may turn from its nodes' normal, degrees: a round wall
# meshed at a tenth of its radius turns about 3, a cone meshed coarser than its outlet
# about 30; a square bin's corner 45.
CURVED_WALL_KINK = 40.0


class SlipWall(Boundary):
    """v.n = 0 by a penalty on the accumulated normal displacement; no friction."""

    reports_wall_pressure = True

    def __init__(self, name, spec, ctx, penalty: float):
        super().__init__(name, spec, ctx)
        ds = ctx.ds(name, weighted=False)
        comm = ctx.mesh.comm
        length = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(1.0 * ds)))
        owned = ctx.mesh.topology.index_map(_facet_dim(ctx)).size_local
        count = comm.allreduce(int(np.sum(_facets(ctx, name) < owned)))
        self.facet_size = length / count
        self.length = length
        self.stiffness = ctx.constant(penalty * ctx.E / self.facet_size)
        self.nodal_normal = self._nodal_normal()
        dofs = _boundary_dofs(ctx, name)
        self.nodes = dofs[dofs < ctx.V.dofmap.index_map.size_local]  # owned wall nodes
        # Where the history lives (model.wall_entries): the wall's nodes, or in 3-D each
        # facet's own nodes.
        self.entries = wall_entries(ctx, name, self.nodes, self.nodal_normal)
        # A 3-D wall of a few plane faces keeps each facet's own normal; a curved one
        # (`curved`) its nodes' normals, on the lumped rule (forms.LUMPED_TRIANGLE_RULES).
        self.curved = _gdim(ctx) == 3 and self._is_curved()
        if self.curved:
            self.entries = NodalEntries(ctx, self.nodes, self.nodal_normal)
        self.rule = "lumped" if self.curved else False
        # g n at the entries (zero elsewhere): the accumulated normal displacement g times
        # the entry's normal, so that g n . n_facet = g on the wall's facets.
        self.normal_gap = dolfinx.fem.Function(self.entries.space, name=f"{name}_normal_gap")
        self.gap_levels = Levels(self.normal_gap, ctx.two_levels, f"{name}/normal_gap")
        # The wall's prescribed speed along its outward normal (0 for a symmetry line),
        # parsed once: the residual's UFL and every commit read it.
        self.wall_speed = constant_or_parse(getattr(spec, "normal_velocity", 0.0), ("t",),
                                            f"boundaries.{name}.normal_velocity")

    def _nodal_normal(self):
        """The wall's unit normal at its own nodes (zero elsewhere), from its facets only:
        the facet normals lumped onto the nodes. A P2 triangle's vertex functions integrate
        to zero over it, so a 3-D P2 wall lumps onto its P1 nodes and interpolates the mid-side
        nodes' normals from them (exact on a flat wall)."""
        ctx = self.ctx
        if _gdim(ctx) == 2:
            return self._lumped_normal(ctx.V)
        from hopper_fenicsx.platform import compat
        lumped = self._lumped_normal(compat.vector_space(ctx.mesh, 1), normalise=False)
        if ctx.velocity_degree == 1:
            return self._lumped_normal(ctx.V)
        normal = dolfinx.fem.Function(ctx.V)
        normal.interpolate(lumped)
        values = normal.x.array.reshape(-1, _gdim(ctx))
        on_wall = np.zeros(len(values), bool)
        on_wall[_boundary_dofs(ctx, self.name)] = True
        values[~on_wall] = 0.0
        norms = np.linalg.norm(values, axis=1)
        values[norms > 0] /= norms[norms > 0, None]
        return normal

    def _is_curved(self) -> bool:
        """Whether a 3-D wall's facets face more than MAX_WALL_FACES ways (a curved wall:
        on its faceted surface each facet's own normal would lock the flow along it, a round
        bin's frictionless wall carrying 60% of the fill's weight). A curved wall must be
        smooth: a node whose facets' normals part from its own by more than
        CURVED_WALL_KINK is an edge in it, which the nodal normal cannot hold (split the
        wall there)."""
        entries = self.entries
        normals = np.round(entries.normals, 6) + 0.0
        local = np.unique(normals, axis=0) if len(normals) else np.zeros((0, 3))
        comm = self.ctx.mesh.comm
        planes = np.unique(np.vstack(comm.allgather(local)), axis=0)
        if len(planes) <= MAX_WALL_FACES:
            return False
        nodal = self.nodal_normal.x.array.reshape(-1, 3)[entries.v_blocks]
        cosine = np.einsum("ij,ij->i", nodal, entries.normals)
        worst = comm.allreduce(float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))).max(
            initial=0.0)), op=MPI.MAX)
        if worst > CURVED_WALL_KINK:
            from hopper_fenicsx.errors import SceneError
            raise SceneError(f"boundaries.{self.name}", f"a curved 3-D wall must be smooth: "
                             f"its facets turn by {worst:.0f} degrees from a node's normal "
                             f"(at most {CURVED_WALL_KINK:.0f}); make each face of an edge "
                             "its own boundary (docs/three-d.md)")
        return True

    @property
    def normal(self):
        """The normal the weak form holds the wall's velocity along: the facet's own on a
        plane-faced wall, the nodes' on a curved one."""
        return self.nodal_normal if self.curved else self.ctx.normal

    def _lumped_normal(self, space, normalise: bool = True):
        ctx = self.ctx
        ds = ctx.ds(self.name, weighted=False)
        w = ufl.TestFunction(space)
        num = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(ufl.dot(ctx.normal, w) * ds))
        den = dolfinx.fem.petsc.assemble_vector(
            dolfinx.fem.form(ufl.dot(ufl.as_vector([1.0] * _gdim(ctx)), w) * ds))
        for vec in (num, den):
            vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        normal = dolfinx.fem.Function(space)
        n_local = space.dofmap.index_map.size_local * _gdim(ctx)
        values = np.zeros(n_local)
        on_wall = np.abs(den.array_r[:n_local]) > 0
        values[on_wall] = num.array_r[:n_local][on_wall] / den.array_r[:n_local][on_wall]
        values = values.reshape(-1, _gdim(ctx))
        if normalise:
            norms = np.linalg.norm(values, axis=1)
            values[norms > 0] /= norms[norms > 0, None]
        normal.x.array[:n_local] = values.ravel()
        normal.x.scatter_forward()
        return normal

    def normal_pressure(self):
        """p_n at the quadrature points, compressive positive: the penalty on the normal
        gap after the step, g + dt (v.n - v_w)."""
        ctx = self.ctx
        penetration_rate = ufl.dot(ctx.v, self.normal)
        speed = self.wall_speed
        if not (speed.is_constant and speed.value() == 0.0):
            penetration_rate = penetration_rate - speed.ufl(t=ctx.time)
        return self.stiffness * (ufl.dot(self.gap_levels.base, self.normal)
                                 + ctx.dt * penetration_rate)

    def traction(self):
        return -self.normal_pressure() * self.normal

    def traction_form(self, direction):
        return ufl.dot(self.traction(), direction) * self.ctx.ds(self.name, nodal=self.rule)

    def terms(self):
        ctx = self.ctx
        return {f"wall_normal:{self.name}":
                self.normal_pressure() * ufl.dot(ctx.w, self.normal)
                * ctx.ds(self.name, nodal=self.rule)}

    # --- nodal values for the wall stations ----------------------------------------------
    def _nodal(self, function):
        return function.x.array.reshape(-1, _gdim(self.ctx))[self.nodes]

    def station_values(self) -> dict:
        """Per station (owned wall node): coordinates, normal, p_n, the friction's tau and
        slip, and the wall-frame velocity."""
        return self._weighed_nodes(self._node_values())

    def _node_values(self) -> dict:
        """Per owned wall node (p_n of a 3-D wall: the mean of its facets' at the node)."""
        n = self._nodal(self.nodal_normal)
        tangent = up_the_wall(n)
        v = self._nodal(self.ctx.v)
        entries = self.entries
        p_n = entries.per_node(float(self.stiffness.value) * np.einsum(
            "ij,ij->i", entries.get(self.normal_gap), entries.normals))
        xyz = self.ctx.V.tabulate_dof_coordinates()[self.nodes]
        heights = {"z": xyz[:, 2]} if n.shape[1] == 3 else {}
        values = {"x": xyz[:, 0], "y": xyz[:, 1], **heights, "normal": n, "tangent": tangent,
                "p_n": p_n,
                "tau": np.zeros(len(self.nodes)), "slip": np.zeros(len(self.nodes), bool),
                "v_n": np.einsum("ij,ij->i", v, n), "v_t": np.einsum("ij,ij->i", v, tangent)}
        return values

    def _weighed_nodes(self, values: dict) -> dict:
        """A 3-D wall's stations are the nodes its friction rule weighs (a P2 wall's
        mid-sides): a P2 vertex carries neither friction nor a share of a uniform pressure,
        so what its history holds is no wall pressure."""
        if _gdim(self.ctx) == 2:
            return values
        keep = self.entries.per_node(self.entries.active, reduce="any")
        return {k: v[keep] for k, v in values.items()}

    def _advance_gap(self):
        """g = g_base + dt v.n at the entries (then shared with the ghosts)."""
        entries = self.entries
        n, v = entries.normals, entries.v()
        dt = float(self.ctx.dt.value)
        speed = float(self.wall_speed.numpy(t=float(self.ctx.time.value)))
        base = entries.get(self.gap_levels.base)
        gap = np.einsum("ij,ij->i", base, n) + dt * (np.einsum("ij,ij->i", v, n) - speed)
        entries.set(self.normal_gap, gap[:, None] * n)

    def commit(self):
        self._advance_gap()

    def state(self):
        return {"normal_gap": self.normal_gap.x.array.copy()}

    def checkpoint_rows(self, values: np.ndarray, nodes: np.ndarray):
        """(rows, their points, how many this rank owns) of one of state()'s arrays, for
        the checkpoint (model.state): on V's nodes, on the 3-D history's own points, or
        one row per entry (`nodes`: V's node coordinates)."""
        gdim = _gdim(self.ctx)
        points = self.entries.points()
        if len(values) == len(nodes) * gdim and points is None:
            return values.reshape(len(nodes), -1), nodes, self.ctx.V.dofmap.index_map.size_local
        if points is not None and len(values) == len(points[0]) * gdim:
            return values.reshape(len(points[0]), -1), *points
        where = nodes[self.nodes] if points is None else points[0][self.entries.blocks]
        return values.reshape(-1, 1), where, len(where)

    def levels(self):
        return [self.gap_levels]

    def load_state(self, state):
        if "normal_gap" in state:
            self.normal_gap.x.array[:] = state["normal_gap"]


# Squared trial tractions below TIE_FLOOR E^2 count as zero (a tie, see friction_traction).
TIE_FLOOR = 1e-24


class FrictionWall(SlipWall):
    """SlipWall plus Coulomb friction with an elastic-stick predictor (see module doc)."""

    def __init__(self, name, spec, ctx, penalty: float, stick_penalty: float):
        super().__init__(name, spec, ctx, penalty)
        self.mu_w = spec.mu_w
        # The tangential stiffness of the elastic-stick predictor, apart from the normal
        # penalty's: the stick band |dv_t| < mu_w p_n / (k_t dt) is what a Newton step must
        # land in where the wall starts to slide (docs/three-d.md, "The wall's stick
        # stiffness").
        self.stick_stiffness = ctx.constant(stick_penalty * ctx.E / self.facet_size)
        # A wall without friction is a SlipWall (pruning.py); one kept with mu_w = 0
        # (prune=False) has its coefficient as a Constant, which UFL cannot fold away.
        self._mu_w_form = spec.mu_w if spec.mu_w > 0 else ctx.constant(0.0)
        space = self.entries.space
        self.friction_history = dolfinx.fem.Function(space)  # committed t_t at the entries
        self.friction_levels = Levels(self.friction_history, ctx.two_levels,
                                      f"{name}/friction_history")
        self.tie_direction = dolfinx.fem.Function(space)  # the slip branch taken at ties
        self._ties = None
        self._slipping = np.zeros(len(self.entries.blocks), bool)

    def friction_traction(self, frozen_limit: bool = False):
        """The returned tangential traction at the quadrature points (UFL); `frozen_limit`:
        its limit mu_w p_n read at ctx.v_frozen, a copy of the iterate, so without the
        derivative in the normal velocity (preconditioner_terms)."""
        ctx = self.ctx
        n = self.normal
        history = self.friction_levels.base

        def tangential(a):
            return a - ufl.dot(a, n) * n

        trial = tangential(history) - self.stick_stiffness * ctx.dt * tangential(ctx.v)
        p_n = self.normal_pressure()
        if frozen_limit:
            p_n = ufl.replace(p_n, {ctx.v: ctx.v_frozen})
        # Written with ge() rather than max_value so that an unloaded wall (p_n = 0, as at the
        # start of filling) still linearises the friction's growth with the pressure.
        limit = self._mu_w_form * ufl.conditional(ufl.ge(p_n, 0.0), p_n, 0.0)
        squared = ufl.dot(trial, trial)
        # The floor keeps the slip branch's derivative finite where the trial vanishes.
        magnitude = ufl.sqrt(squared + TIE_FLOOR * ctx.E ** 2)
        returned = ufl.conditional(ufl.gt(magnitude, limit), limit * trial / magnitude, trial)
        width = ctx.friction_smoothing
        if width is not None:
            # In a continuation stage the corner between stick and slip is rounded (a smooth
            # max of |trial| and the limit over width * limit), as the bulk is made viscous:
            # where the trial is near the limit along a wall at its friction angle, Newton
            # on the sharp corner flips nodes between the branches (docs/performance.md).
            gap = magnitude - limit
            rounded = 0.5 * (magnitude + limit + ufl.sqrt(gap * gap + (width * limit) ** 2
                                                          + TIE_FLOOR * ctx.E ** 2))
            returned = ufl.conditional(ufl.gt(width, 0.0), limit * trial / rounded, returned)
        # A tie (trial and limit both zero: an unloaded wall at rest, the first iterate of a
        # fill) has value zero on either branch but no derivative: the return is positively
        # homogeneous there, so which branch is right depends on the solution. The branch is
        # the one the step's elastic predictor picks (`choose_tie_branches`): slip along
        # `tie_direction` where the predicted trial exceeds the predicted limit, stick
        # (tie_direction = 0) where it does not (a body at rest below the friction angle).
        slip_tie = ufl.gt(ufl.dot(self.tie_direction, self.tie_direction), 0.5)
        at_tie = ufl.conditional(slip_tie, limit * self.tie_direction, trial)
        return ufl.conditional(ufl.le(squared, TIE_FLOOR * ctx.E ** 2), at_tie, returned)

    def _tie_mask(self) -> np.ndarray:
        """Entries (wall nodes) whose trial traction and limit both vanish at the current v."""
        trial, limit = self._nodal_trial()
        floor = TIE_FLOOR * self.ctx.E ** 2
        return (np.einsum("ij,ij->i", trial, trial) <= floor) & (limit ** 2 <= floor)

    def tie_counts(self) -> tuple[int, int]:
        """(wall nodes at a tie at the current iterate, wall nodes), over all ranks. A wall
        kept with mu_w = 0 (prune=False) counts as none, as the SlipWall it is pruned to, so
        that both take the same path (the solver's start from rest)."""
        if self.mu_w == 0:
            return 0, 0
        comm = self.ctx.mesh.comm
        return (comm.allreduce(int(self._tie_mask().sum())),
                comm.allreduce(len(self.entries.blocks)))

    def mark_ties(self) -> None:
        """Remember the ties of the step's first iterate (before the predictor moves v)."""
        self._ties = self._tie_mask()

    def choose_tie_branches(self, predicted: bool) -> None:
        """At the remembered ties: slip along the predicted trial where the prediction (v
        now holds the elastic predictor) slides, stick elsewhere; `predicted = False`
        resets every tie to stick (the elastic branch) for the predictor itself."""
        values = np.zeros((len(self.entries.blocks), _gdim(self.ctx)))
        if predicted and self._ties is not None:
            trial, limit = self._nodal_trial()
            magnitude = np.linalg.norm(trial, axis=1)
            slide = self._ties & (magnitude > limit) & (magnitude > 0)
            values[slide] = trial[slide] / magnitude[slide, None]
        self.entries.set(self.tie_direction, values, clear=True, part="tangential")

    def traction(self):
        return super().traction() + self.friction_traction()

    def terms(self, frozen_limit: bool = False):
        terms = super().terms()
        terms[f"wall_friction:{self.name}"] = (
            -ufl.dot(self.friction_traction(frozen_limit), self.ctx.w)
            * self.ctx.ds(self.name, nodal=self.rule or True))
        return terms

    def preconditioner_terms(self):
        """The terms with the friction limit frozen at the iterate. On the slip branch the
        returned traction's derivative in the normal velocity, mu_w k dt s n^T at a node (s
        the slip direction), is as large as the penalty's own and unsymmetric: where s and
        n lean against each other it makes diagonal entries negative: ML built on such a
        matrix stalls, GAMG on two ranks slows (docs/three-d.md). Without it the matrix is
        the stick or slip return's in the wall's plane and the penalty's across it; GMRES
        applies the exact Jacobian, to which the missing part is a rank-one term a node."""
        return self.terms(frozen_limit=True)

    def traction_form(self, direction):
        """The wall's normal push with its own rule, the friction with the nodal one."""
        normal_part = ufl.dot(SlipWall.traction(self), direction) * self.ctx.ds(
            self.name, nodal=self.rule)
        return normal_part + ufl.dot(self.friction_traction(), direction) * self.ctx.ds(
            self.name, nodal=self.rule or True)

    def _nodal_trial(self):
        """(trial traction, limit mu_w max(p_n, 0)) at the entries, for the current v and the
        step's base history (the committed one in backward Euler)."""
        ctx, entries = self.ctx, self.entries
        n = entries.normals
        stiffness = float(self.stiffness.value)
        dt = float(ctx.dt.value)
        gap, v = entries.get(self.gap_levels.base), entries.v()
        speed = float(self.wall_speed.numpy(t=float(ctx.time.value)))
        p_n = stiffness * (np.einsum("ij,ij->i", gap + dt * v, n) - dt * speed)

        def tangential(a):
            return a - np.einsum("ij,ij->i", a, n)[:, None] * n

        trial = tangential(entries.get(self.friction_levels.base)) \
            - float(self.stick_stiffness.value) * dt * tangential(v)
        return trial, self.mu_w * np.maximum(p_n, 0.0)

    def _nodal_return(self):
        """The friction return at the entries, from the converged v and the history."""
        trial, limit = self._nodal_trial()
        magnitude = np.linalg.norm(trial, axis=1)
        slipping = magnitude > limit
        scale = np.ones_like(magnitude)
        scale[slipping] = limit[slipping] / magnitude[slipping]
        return trial * scale[:, None], slipping

    def commit(self):
        """The friction return reads the gap of the step's start, so it goes first."""
        returned, self._slipping = self._nodal_return()
        self.entries.set(self.friction_history, returned, clear=True, part="tangential")
        super().commit()

    def state(self):
        return {**super().state(), "friction_history": self.friction_history.x.array.copy(),
                "slipping": self._slipping.copy()}

    def levels(self):
        return [*super().levels(), self.friction_levels]

    def load_state(self, state):
        super().load_state(state)
        if "friction_history" in state:
            self.friction_history.x.array[:] = state["friction_history"]
            self._slipping[:] = state["slipping"]

    def _node_values(self):
        values = super()._node_values()
        entries = self.entries
        traction = entries.get(self.friction_history)
        if _gdim(self.ctx) == 2:
            values["tau"] = np.einsum("ij,ij->i", traction, values["tangent"])
            values["slip"] = self._slipping.copy()
            return values
        # 3-D: each facet's traction along its own meridian, averaged at the node.
        along = np.einsum("ij,ij->i", traction, up_the_wall(entries.normals))
        values["tau"] = entries.per_node(along)
        # A station slips where most of its facets do (each facet returns its own traction).
        slipping = entries.per_node(self._slipping & entries.active)
        weighed = entries.per_node(entries.active)
        values["slip"] = slipping > 0.5 * np.maximum(weighed, 1e-300)
        return values

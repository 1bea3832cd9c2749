"""What the committed state measures: the boundaries' reactions, the fill's weight, mass
fluxes, kinetic energy and rate of momentum (`Measures`, one per Problem, which compiles
each form once), and the wall stations of wall_pressure.csv (`WallStations`).

Everything here is collective and reads the committed state: call it inside
`Problem.committed_state()` (the per-step figures of `Problem.step_quantities` excepted,
which read v^n just after a commit).
"""
from __future__ import annotations

import typing

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc


class Reaction(typing.NamedTuple):
    """The force a boundary exerts on the material (N per metre depth; N of the whole silo
    in an axisymmetric scene, where Fy is the resultant and Fx the sum of the radial pushes,
    which cancel as vectors around the axis)."""
    Fx: float
    Fy: float
    # -F.n and F.t with the boundary's own outward normal n and tangent t at each point (at
    # each support node), summed: on a boundary of several straight pieces (both bin walls
    # of the full model) the pieces' normal forces add up instead of cancelling.
    F_normal: float  # the boundary's push on the material: compressive positive
    F_tangential: float  # along t, which points up the boundary (along +x where it is level)


class Reaction3D(typing.NamedTuple):
    """Reaction of a 3-D scene (N; z is up): the components, then -F.n and F.t with t the
    boundary's meridian, pointing up it (the stations' tangent, walls.up_the_wall)."""
    Fx: float
    Fy: float
    Fz: float
    F_normal: float
    F_tangential: float


def boundary_tangent(n):
    """The unit tangent pointing up the boundary at outward normal n: the wall stations'
    (walls.up_the_wall). Plane: (-n_y, n_x) turned up (along +x where it is level);
    3-D: the vertical's projection onto the boundary (+x's where it is level)."""
    if n.ufl_shape[0] == 2:
        up = ufl.conditional(ufl.gt(abs(n[0]), 1e-12), ufl.sign(n[0]), -ufl.sign(n[1]))
        return up * ufl.as_vector([-n[1], n[0]])
    e_z, e_x = ufl.as_vector([0.0, 0.0, 1.0]), ufl.as_vector([1.0, 0.0, 0.0])
    meridian = e_z - n[2] * n
    level = e_x - n[0] * n
    steep = ufl.gt(ufl.dot(meridian, meridian), 1e-16)
    t = ufl.conditional(steep, meridian, level)
    return t / ufl.sqrt(ufl.dot(t, t))


def _unit_vectors(gdim: int) -> list:
    return [ufl.as_vector([1.0 if i == k else 0.0 for i in range(gdim)]) for k in range(gdim)]



class Measures:
    """The integrals of one Problem's committed state; each form compiled on first use."""

    def __init__(self, problem):
        self.problem = problem
        self._flux_forms = {}
        self._kinetic_form = None
        self._momentum_form = None
        self._reaction_parts = None  # built on the first reactions()

    def weight(self) -> float:
        """The fill's weight per metre depth at the current gravity (N/m; N of the whole
        silo if axisymmetric)."""
        p = self.problem
        g = -float(p.ctx.gravity.value[-1])  # gravity is along -y, in 3-D -z
        return p.ctx.around * p.assemble_total(p.scene.material.rho * g * p.ctx.dx)

    def _total(self, form) -> float:
        """A compiled scalar form, summed over the ranks, of the whole silo if axisymmetric."""
        p = self.problem
        return p.ctx.around * p.comm.allreduce(dolfinx.fem.assemble_scalar(form), op=MPI.SUM)

    def mass_flux(self, name: str) -> float:
        """Outward mass flux rho v.n through a boundary part (kg/s per metre depth; of the
        whole silo in an axisymmetric scene: 2 pi r rho v.n)."""
        p = self.problem
        if name not in p.ctx.boundary_ids:
            return 0.0
        if name not in self._flux_forms:
            self._flux_forms[name] = dolfinx.fem.form(
                p.scene.material.rho * ufl.dot(p.v, p.ctx.normal) * p.ctx.ds(name))
        return self._total(self._flux_forms[name])

    def kinetic_energy(self) -> float:
        """Of the committed velocity, J per metre depth (the whole silo's if axisymmetric;
        collective)."""
        p = self.problem
        if self._kinetic_form is None:
            v = p.v_n
            self._kinetic_form = dolfinx.fem.form(
                0.5 * p.scene.material.rho * ufl.dot(v, v) * p.ctx.dx)
        return self._total(self._kinetic_form)

    def momentum_rate_vertical(self) -> float:
        """The fill's rate of vertical momentum in the last committed step (N/m, up
        positive): the integral of rho ((v^n - v_base) / dt + grad(v^n) v^n) . e_y (v_base
        and dt the scheme's, model.time_scheme: v^(n-1) and the step in backward Euler),
        the inertia and convection terms of the residual tested with the constant e_y. The
        discrete momentum balance of the step is then reactions = weight + this (zero in a
        quasi-static scene, and before any step)."""
        p = self.problem
        # Problem.commit keeps v^(n-1) and the step's dt for this (private attributes: their
        # names are --explain's list of the fields a problem holds).
        if p._v_before is None or float(p._momentum_dt.value) == 0.0:
            return 0.0
        if self._momentum_form is None:
            # The residual's own terms, at the committed step: e_y for the test function,
            # v^n for the iterate, v^(n-1) for v^n.
            ctx = p.ctx
            up = np.zeros(p.mesh.geometry.dim)
            up[-1] = 1.0  # e_y in a section, e_z in 3-D
            e_y = dolfinx.fem.Constant(p.mesh, up.astype(PETSc.ScalarType))
            terms = p.terms["inertia"] + p.terms["momentum_convection"]
            self._momentum_form = dolfinx.fem.form(ufl.replace(terms, {
                ctx.w: e_y, ctx.v: p.v_n, ctx.v_base: p._v_before,
                ctx.inverse_dt: 1.0 / p._momentum_dt}))
        return self._total(self._momentum_form)

    def _assembled_rows(self, form) -> np.ndarray:
        """The owned nodes' rows (one per node, [x, y] or [x, y, z]) of an assembled linear
        form."""
        vec = dolfinx.fem.petsc.assemble_vector(form)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        rows = vec.array_r.reshape(-1, self.problem.mesh.geometry.dim).copy()
        vec.destroy()
        return rows

    def _build_reaction_parts(self) -> list:
        """Per boundary, what its reaction is made of (compiled once):
        ("support", nodes, normals, tangents): a Dirichlet boundary, whose force on each
        owned support node is that node's residual row, with the boundary's unit frame there;
        ("traction", forms): a wall or loaded boundary, the integrals of its traction (the
        one the residual uses) along x, y, -n and t; ("free",): nothing to integrate."""
        ctx = self.problem.ctx
        n = ctx.normal
        t = boundary_tangent(n)
        parts = []
        for boundary in self.problem.boundaries:
            nodes = getattr(boundary, "support_nodes", None)
            if nodes is not None:
                frame = []
                for direction in (n, t):  # geometry: unweighted (an axis node has r = 0)
                    rows = self._assembled_rows(dolfinx.fem.form(
                        ufl.dot(direction, ctx.w) * ctx.ds(boundary.name, weighted=False)))[nodes]
                    frame.append(rows / np.linalg.norm(rows, axis=1)[:, None])
                parts.append(("support", nodes, *frame))
            elif not boundary.terms():
                parts.append(("free",))
            else:
                directions = (*_unit_vectors(ctx.mesh.geometry.dim), -n, t)
                parts.append(("traction", [dolfinx.fem.form(boundary.traction_form(d))
                                           for d in directions]))
        return parts

    def reactions(self) -> dict[str, Reaction]:
        """The force each boundary exerts on the material, by name (see `Reaction`).
        Collective; of the committed state inside committed_state()."""
        p = self.problem
        if self._reaction_parts is None:
            self._reaction_parts = self._build_reaction_parts()
        gdim = p.mesh.geometry.dim
        local = np.zeros((len(p.boundaries), gdim + 2))
        rows = None
        for i, part in enumerate(self._reaction_parts):
            if part[0] == "traction":
                local[i] = [dolfinx.fem.assemble_scalar(form) for form in part[1]]
            elif part[0] == "support":
                # The residual without the Dirichlet rows is the support force on each dof.
                if rows is None:
                    rows = self._assembled_rows(p.residual_form)
                _, nodes, normals, tangents = part
                force = rows[nodes]
                local[i] = [*force.sum(axis=0), -np.sum(force * normals),
                            np.sum(force * tangents)]
        total = p.ctx.around * p.comm.allreduce(local, op=MPI.SUM)
        kind = Reaction if gdim == 2 else Reaction3D
        return {b.name: kind(*map(float, total[i])) for i, b in enumerate(p.boundaries)}

    def vertical_reactions(self) -> dict:
        """Vertical force (N/m, up positive) that each boundary exerts on the fill."""
        return {name: reaction[self.problem.mesh.geometry.dim - 1]
                for name, reaction in self.reactions().items()}


class WallStations:
    """Wall pressures at the wall nodes, gathered to rank 0 with arc length from the top."""

    def __init__(self, problem):
        self.problem = problem
        self.comm = problem.comm
        self.segments = {w.name: self._gather_segments(w) for w in problem.walls}

    def _gather_segments(self, wall):
        """End points of the wall's facets (owned facets only), on rank 0."""
        ctx = self.problem.ctx
        tags = ctx.facet_tags
        owned = ctx.mesh.topology.index_map(1).size_local
        facets = tags.indices[(tags.values == ctx.boundary_ids[wall.name]) & (tags.indices < owned)]
        coords = ctx.V.tabulate_dof_coordinates()
        segments = []
        for facet in facets:
            # remote=False: the facet is owned here, and the call must not be collective.
            nodes = coords[dolfinx.fem.locate_dofs_topological(ctx.V, 1, np.array([facet]),
                                                               remote=False)]
            gaps = np.linalg.norm(nodes[:, None, :2] - nodes[None, :, :2], axis=2)
            a, b = np.unravel_index(np.argmax(gaps), gaps.shape)
            segments.append(np.concatenate([nodes[a, :2], nodes[b, :2]]))
        gathered = self.comm.gather(np.array(segments).reshape(-1, 4), root=0)
        return _arc_lengths(np.vstack(gathered)) if self.comm.rank == 0 else None

    def rows(self, t: float) -> list[dict]:
        """One dict per wall station, on rank 0 (empty elsewhere)."""
        out = []
        for wall in self.problem.walls:
            values = wall.station_values()
            local = np.column_stack([values[k].astype(float) for k in
                                     ("x", "y", "p_n", "tau", "v_n", "v_t", "slip")])
            gathered = self.comm.gather(local, root=0)
            if self.comm.rank != 0:
                continue
            table = np.vstack(gathered)
            segments = self.segments[wall.name]
            s = _station_arc_length(table[:, :2], segments)
            facet = _facet_means(table[:, :2], table[:, 2:4], segments)
            order = np.lexsort((table[:, 0], s))
            for i in order:
                x, y, p_n, tau, v_n, v_t, slip = table[i]
                out.append({"time": t, "wall": wall.name, "x": x, "y": y, "s": s[i],
                            "p_n": p_n, "tau": tau, "v_n": v_n, "v_t": v_t, "slip": int(slip),
                            "p_n_facet": facet[i, 0], "tau_facet": facet[i, 1]})
        return out


def _facet_means(points: np.ndarray, values: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Per station, the mean of `values` (columns) over the wall facets it lies on.

    A facet's mean uses the wall integrals' own Gauss-Lobatto rule (Simpson on a P2 facet,
    whose mid-side node is a station; the trapezoid on a P1 facet), so it is the facet's
    force divided by its length. A vertex takes the length-weighted mean of its facets.
    Nodal values of a P2 wall carry a mode between vertices and mid-sides that has no
    resultant; the facet means do not.
    """
    scale = np.ptp(points, axis=0).max() if len(points) else 1.0

    def station(p):
        distance = np.linalg.norm(points - p, axis=1)
        i = int(np.argmin(distance))
        return i if distance[i] < 1e-8 * scale else None

    total = np.zeros_like(values)
    length = np.zeros(len(points))
    for segment in segments:
        a, b = segment[0:2], segment[2:4]
        ends, mid = (station(a), station(b)), station(0.5 * (a + b))
        if mid is None:
            members, mean = ends, 0.5 * (values[ends[0]] + values[ends[1]])
        else:
            members = (*ends, mid)
            mean = (values[ends[0]] + 4 * values[mid] + values[ends[1]]) / 6
        facet_length = float(np.linalg.norm(b - a))
        for i in members:
            total[i] += facet_length * mean
            length[i] += facet_length
    return total / np.maximum(length, 1e-300)[:, None]


def _arc_lengths(segments: np.ndarray) -> np.ndarray:
    """Per segment [xa, ya, xb, yb, s_a, s_b]: arc length from the top end of its chain.

    Segments sharing end points form chains (a full model's two bin walls are two chains);
    each chain is walked from its higher end.
    """
    key = lambda p: (round(p[0], 9), round(p[1], 9))  # noqa: E731
    ends = {}
    for i, seg in enumerate(segments):
        for side in (0, 1):
            ends.setdefault(key(seg[2 * side:2 * side + 2]), []).append((i, side))
    result = np.zeros((len(segments), 6))
    result[:, :4] = segments
    done = np.zeros(len(segments), bool)
    while not done.all():
        # Start a chain at the highest free end point of the remaining segments.
        candidates = [(p, refs) for p, refs in ends.items()
                      if any(not done[i] for i, _ in refs)]
        free_ends = [(p, r) for p, r in candidates if sum(not done[i] for i, _ in r) == 1]
        point, _ = max(free_ends or candidates, key=lambda item: (item[0][1], -item[0][0]))
        s = 0.0
        while True:
            nxt = [(i, side) for i, side in ends[point] if not done[i]]
            if not nxt:
                break
            i, side = nxt[0]
            a = segments[i, 2 * side:2 * side + 2]
            b = segments[i, 2 * (1 - side):2 * (1 - side) + 2]
            length = float(np.linalg.norm(b - a))
            result[i, 4 + side], result[i, 5 - side] = s, s + length
            done[i] = True
            s += length
            point = key(b)
    return result


def _station_arc_length(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Arc length of each station from the segment it lies on."""
    a, b = segments[:, 0:2], segments[:, 2:4]
    ab = b - a
    lengths = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    rel = points[:, None, :] - a[None, :, :]
    tt = np.clip(np.einsum("kij,ij->ki", rel, ab) / lengths, 0.0, 1.0)
    foot = a[None] + tt[..., None] * ab[None]
    nearest = np.argmin(np.linalg.norm(points[:, None, :] - foot, axis=2), axis=1)
    k = np.arange(len(points))
    s_a, s_b = segments[nearest, 4], segments[nearest, 5]
    return s_a + tt[k, nearest] * (s_b - s_a)

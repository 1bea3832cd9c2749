"""Where a wall keeps its history (the normal gap, the friction traction, the tie branches):
one entry per wall node in a plane section, one per node of each wall facet in 3-D.

A plane section's wall is integrated on its nodes (forms.facet_quadrature_metadata), so a
node's one history along its nodal normal is what every facet around it reads. A 3-D wall's
facets meet at angles (a faceted round wall, a square bin's corners), and a node's mean
normal is none of theirs: there the history is a discontinuous P_k field on the wall's
cells, whose trace on each facet is that facet's own, kept along the facet's own normal.
Then the committed gap is exactly what the converged step's penalty read (v.n_f is P_k on
a flat facet), and the friction's return at a facet's nodes is the residual's.
"""
from __future__ import annotations

import dolfinx.fem
import numpy as np
from petsc4py import PETSc

from hopper_fenicsx.model.boundary_base import _facets, _gdim
from hopper_fenicsx.model.stations_3d import facet_rule
from hopper_fenicsx.platform import compat


class NodalEntries:
    """A plane section's: the wall's owned nodes, the history in V, the nodal normal."""

    def __init__(self, ctx, nodes: np.ndarray, nodal_normal):
        self.ctx, self.space = ctx, ctx.V
        self.blocks = self.v_blocks = nodes
        self.normals = nodal_normal.x.array.reshape(-1, _gdim(ctx))[nodes]
        self.active = np.ones(len(nodes), bool)

    def get(self, function) -> np.ndarray:
        return function.x.array.reshape(-1, _gdim(self.ctx))[self.blocks]

    def v(self) -> np.ndarray:
        return self.get(self.ctx.v)

    def set(self, function, values, clear: bool = False, part: str = "normal") -> None:
        array = function.x.array.reshape(-1, _gdim(self.ctx))
        if clear:
            array[:] = 0.0
        array[self.blocks] = values
        function.x.scatter_forward()

    def per_node(self, values: np.ndarray, reduce: str = "mean") -> np.ndarray:
        return values

    def points(self):
        """None: the history is in V, checkpointed on V's nodes."""
        return None


class FacetEntries:
    """A 3-D wall's: each (owned cell's wall facet, node of it), the history in DG_k."""

    def __init__(self, ctx, name: str, nodes: np.ndarray):
        mesh = ctx.mesh
        tdim = mesh.topology.dim
        self.ctx, self.nodes = ctx, nodes
        self.space = compat.tensor_dg_space(mesh, ctx.velocity_degree, tdim)
        mesh.topology.create_connectivity(tdim - 1, tdim)
        cells_of = mesh.topology.connectivity(tdim - 1, tdim)
        owned_cells = mesh.topology.index_map(tdim).size_local
        node_x = ctx.V.tabulate_dof_coordinates()
        history_x = self.space.tabulate_dof_coordinates()
        blocks, v_blocks, normals, active = [], [], [], []
        for facet in _facets(ctx, name):
            cell = int(cells_of.links(facet)[0])
            if cell >= owned_cells:  # its owner keeps it
                continue
            on_facet = dolfinx.fem.locate_dofs_topological(ctx.V, tdim - 1, np.array([facet]),
                                                           remote=False)
            cell_blocks = self.space.dofmap.cell_dofs(cell)
            gaps = np.linalg.norm(history_x[cell_blocks][None] - node_x[on_facet][:, None], axis=2)
            blocks.append(cell_blocks[np.argmin(gaps, axis=1)])
            v_blocks.append(on_facet)
            normal = _facet_normal(node_x[on_facet], history_x[cell_blocks].mean(axis=0))
            normals.append(np.broadcast_to(normal, (len(on_facet), 3)))
            active.append(facet_rule(node_x[on_facet]) > 0)
        self.blocks = np.concatenate(blocks) if blocks else np.zeros(0, np.int32)
        self.v_blocks = np.concatenate(v_blocks) if v_blocks else np.zeros(0, np.int32)
        self.normals = np.vstack(normals) if normals else np.zeros((0, 3))
        # The entries the friction's nodal rule weighs (all of P1's; P2's mid-sides): a P2
        # vertex carries no friction, so its return says nothing of the wall's.
        self.active = np.concatenate(active) if active else np.zeros(0, bool)
        # Entry -> its wall node in a V function (owned or ghost), to sum onto the nodes.
        self._sums = dolfinx.fem.Function(ctx.V)
        self._points = history_x + 1e-3 * (
            self._cell_centres(history_x) - history_x)  # one key per (cell, node)

    def _cell_centres(self, history_x):
        """Per DG block, its cell's centre (the mean of the cell's DG nodes)."""
        dofmap = self.space.dofmap
        centres = np.zeros_like(history_x)
        cells = self.ctx.mesh.topology.index_map(self.ctx.mesh.topology.dim)
        for cell in range(cells.size_local + cells.num_ghosts):
            blocks = dofmap.cell_dofs(cell)
            centres[blocks] = history_x[blocks].mean(axis=0)
        return centres

    def get(self, function) -> np.ndarray:
        return function.x.array.reshape(-1, 3)[self.blocks]

    def v(self) -> np.ndarray:
        return self.ctx.v.x.array.reshape(-1, 3)[self.v_blocks]

    def set(self, function, values, clear: bool = False, part: str = "normal") -> None:
        """Write the entries' vectors. A cell with two wall facets (at an edge of the wall)
        has one block for both at their shared nodes: the block takes the vector x whose
        `part` ("normal": x.n_e; "tangential": x - (x.n_e) n_e) is each entry's, in the
        least-squares sense: exact for a normal part (two normals, three components), and
        for a tangential one but along the shared edge, where it takes the entries' mean."""
        array = function.x.array.reshape(-1, 3)
        if clear:
            array[:] = 0.0
        values = np.asarray(values, float)
        n = self.normals
        projector = np.einsum("ei,ej->eij", n, n)
        if part == "tangential":
            projector = np.eye(3) - projector
        blocks, where = np.unique(self.blocks, return_inverse=True)
        A = np.zeros((len(blocks), 3, 3))
        b = np.zeros((len(blocks), 3))
        np.add.at(A, where, projector)
        np.add.at(b, where, np.einsum("eij,ej->ei", projector, values))
        x = np.einsum("bij,bj->bi", np.linalg.pinv(A, rcond=1e-10), b)
        array[blocks] = x
        function.x.scatter_forward()

    def per_node(self, values: np.ndarray, reduce: str = "mean") -> np.ndarray:
        """Per owned wall node (`nodes`), the mean (or "any") of its entries' scalars, over
        every rank's entries (summed onto the owner)."""
        sums = self._sums.x.array.reshape(-1, 3)
        sums[:] = 0.0
        np.add.at(sums[:, 0], self.v_blocks, np.asarray(values, float))
        np.add.at(sums[:, 1], self.v_blocks, 1.0)
        vec = compat.petsc_vec(self._sums)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        total, count = sums[self.nodes, 0], np.maximum(sums[self.nodes, 1], 1.0)
        return total > 0 if reduce == "any" else total / count

    def points(self):
        """(a unique point per DG block, owned blocks): the checkpoint's keys."""
        return self._points, self.space.dofmap.index_map.size_local


def _facet_normal(points: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """The unit normal of the plane through a facet's nodes, pointing away from `inside`."""
    a = points[0]
    b = points[np.argmax(np.linalg.norm(points - a, axis=1))]
    c = points[np.argmax(np.linalg.norm(np.cross(points - a, b - a), axis=1))]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    return normal if normal @ (a - inside) > 0 else -normal


def wall_entries(ctx, name: str, nodes: np.ndarray, nodal_normal):
    return NodalEntries(ctx, nodes, nodal_normal) if _gdim(ctx) == 2 else FacetEntries(
        ctx, name, nodes)

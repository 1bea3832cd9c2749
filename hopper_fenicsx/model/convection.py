"""Explicit convection of the stress history: s* = s - dt v.grad s, by a first-order
upwind exchange between cells applied pointwise (the history lives in a quadrature space,
which has no gradient).

Each point of cell K becomes (1 - theta_K) s_q + I_K: theta_K is the fraction of K's area
that flows in during dt, I_K the inflow's content (the upwind neighbours' cell means, K's own
across a boundary). A uniform s stays uniform, the bounds hold for theta_K <= 1 (`cfl()`),
the scheme is first order and not conservative (the advective form a stress history needs).
The scheme, its properties, the axisymmetric weight and the parallel ghosting are set out in
docs/method.md, "The stress transport scheme".
"""
from __future__ import annotations

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from hopper_fenicsx.platform import compat


class StressConvection:
    """s* = s - dt v.grad s for a history in the quadrature space Q (pointwise upwind).

    mesh, Q: the mesh and the history's quadrature space of `quadrature_degree`, with any
    number of values per point. velocity: a vector Function (read at every call, so it can
    be the committed velocity that the solver updates). dt: a Constant (read at every call).
    radius: r (UFL) of an axisymmetric section, the weight of every integral; None: plane.
    `active`, `cfl()` and `apply()` are collective.
    """

    def __init__(self, mesh, Q, velocity, dt, quadrature_degree: int,
                 facet_quadrature_degree: int = 4, radius=None):
        self.mesh, self.Q, self.velocity, self.dt = mesh, Q, velocity, dt
        self.comm = mesh.comm
        self.bs = Q.dofmap.index_map_bs
        tdim = mesh.topology.dim
        mesh.topology.create_connectivity(tdim - 1, tdim)
        cell_map = mesh.topology.index_map(tdim)
        self._owned_cells = cell_map.size_local

        weights = compat.quadrature_weights(mesh, quadrature_degree)
        self._point_dofs = compat.cell_dofs(Q)  # (cells, points): block indices
        if self._point_dofs.shape[1] != len(weights):
            raise ValueError(f"Q has {self._point_dofs.shape[1]} points per cell, the "
                             f"degree-{quadrature_degree} rule {len(weights)}")
        self._weights = weights / weights.sum()

        scalar0 = compat.scalar_space(mesh, "DG", 0)
        vector0 = compat.tensor_dg_space(mesh, 0, self.bs)
        self._scalar_cell = compat.cell_dofs(scalar0)[:, 0]
        self._vector_cell = compat.cell_dofs(vector0)[:, 0]
        self._mean = dolfinx.fem.Function(vector0, name="cell_mean")
        self._theta = dolfinx.fem.Function(scalar0)
        self._inflow = dolfinx.fem.Function(vector0)
        area = dolfinx.fem.Function(scalar0)

        w, z = ufl.TestFunction(scalar0), ufl.TestFunction(vector0)
        n, v, m = ufl.FacetNormal(mesh), velocity, self._mean
        metadata = {"quadrature_degree": facet_quadrature_degree}
        dS = ufl.Measure("dS", domain=mesh, metadata=metadata)
        ds = ufl.Measure("ds", domain=mesh, metadata=metadata)
        r = 1.0 if radius is None else radius
        r_facet = 1.0 if radius is None else radius("+")  # continuous: either side's
        inflow = r * ufl.max_value(-ufl.dot(v, n), 0.0)  # into the cell whose normal n is
        in_plus = r_facet * ufl.max_value(-ufl.dot(v("+"), n("+")), 0.0)
        in_minus = r_facet * ufl.max_value(-ufl.dot(v("-"), n("-")), 0.0)
        self._theta_form = dolfinx.fem.form(
            dt * (in_plus * w("+") + in_minus * w("-")) * dS + dt * inflow * w * ds)
        self._inflow_form = dolfinx.fem.form(
            dt * (in_plus * ufl.inner(m("-"), z("+")) + in_minus * ufl.inner(m("+"), z("-"))) * dS
            + dt * inflow * ufl.inner(m, z) * ds)
        self._assemble(dolfinx.fem.form(r * w * ufl.dx(domain=mesh)), area)
        self._area = area.x.array[self._scalar_cell]

    # --- assembly -------------------------------------------------------------------------

    @staticmethod
    def _assemble(form, function) -> None:
        """function <- assembled DG0 vector, summed into owners and scattered to ghosts."""
        vec = compat.petsc_vec(function)
        with vec.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(vec, form)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)

    def _cell_theta(self) -> np.ndarray:
        """theta_K of every local cell (ghosts too) for the current velocity and dt."""
        self._assemble(self._theta_form, self._theta)
        return self._theta.x.array[self._scalar_cell] / self._area

    # --- public -----------------------------------------------------------------------------

    @property
    def active(self) -> bool:
        """Whether the velocity is nonzero anywhere (on any rank)."""
        local = bool(np.any(self.velocity.x.array != 0.0))
        return self.comm.allreduce(local, op=MPI.LOR)

    def cfl(self) -> float:
        """The scheme's Courant number max_K theta_K over all ranks: the largest fraction of a
        cell's content replaced in one step. The update is bounded while it is <= 1."""
        theta = self._cell_theta()[:self._owned_cells]
        return self.comm.allreduce(float(theta.max()) if theta.size else 0.0, op=MPI.MAX)

    def apply(self, values: np.ndarray) -> np.ndarray:
        """s* for the point values of Q in its dof order, shape (owned + ghost points, bs)
        (a flat array is accepted too); a new array of the same shape."""
        values = np.asarray(values)
        if not self.active:
            return values.copy()
        s = values.reshape(-1, self.bs)
        cell_values = s[self._point_dofs]  # (cells, points, bs)
        means = np.einsum("q,cqj->cj", self._weights, cell_values)
        self._mean.x.array.reshape(-1, self.bs)[self._vector_cell] = means
        self._mean.x.scatter_forward()
        theta = self._cell_theta()
        self._assemble(self._inflow_form, self._inflow)
        inflow = self._inflow.x.array.reshape(-1, self.bs)[self._vector_cell] / self._area[:, None]
        out = s.copy()
        out[self._point_dofs] = (1.0 - theta)[:, None, None] * cell_values + inflow[:, None, :]
        return out.reshape(values.shape)

"""The cells' mean volumetric part of the B-bar Jacobian (`solver.volumetric = "cell_mean"`).

With B-bar the strain a point's stress sees is its own deviatoric strain plus a third of its
cell's mean volumetric strain. The material's UFL block holds the points' deviatoric part;
the rest couples each cell's mean divergence, which UFL cannot write as an integrand, so it
is assembled here as sparse products over a cell-wise (DG0) space: with
a(u)_K = (1/|K|) int_K div u and C the tangent at the points,

    J = J_dev + G^T Y + Y^T (H + diag(k) Y),    Y = diag(1 / 3|K|) B,

G(r, w) = int dt r dev(C m) : e(w),  H(r, u) = int dt r m . C e_dev(u),  k = int dt r m . C m,
B(r, u) = int r div u (r: a cell's indicator, m: the unit trace vector). The products
couple only dofs of a common cell, a subset of the Jacobian's pattern. Dirichlet dofs' rows
and columns are left out, as the assembled Jacobian has them.
"""
from __future__ import annotations

import dolfinx.fem
import dolfinx.fem.petsc
import ufl
from petsc4py import PETSc

from hopper_fenicsx.materials.mohr_coulomb import deviator
from hopper_fenicsx.platform import compat


class CellMeanVolumetric:
    """The B-bar Jacobian's cell-mean part, assembled at the material's tangent."""

    def __init__(self, ctx, tangent, components: int, bcs):
        mesh = ctx.mesh
        space = compat.scalar_space(mesh, "DG", 0)
        n = components
        C = ufl.as_matrix([[tangent[n * i + j] for j in range(n)] for i in range(n)])
        m = ufl.as_vector([1.0, 1.0, 1.0] + [0.0] * (n - 3))
        r = ufl.TestFunction(space)
        u = ufl.TrialFunction(ctx.V)
        dx = ctx.dx
        # G is assembled transposed (cells by dofs, as B), so that both products are
        # transposed products of matrices of B's pattern, with one pattern between them.
        self._G = dolfinx.fem.form(ctx.stress_power(ctx.dt * deviator(C * m) * r, u) * dx)
        self._H = dolfinx.fem.form(ctx.dt * r * ufl.dot(m, C * deviator(ctx.strain_vector(u)))
                                   * dx)
        self._k = dolfinx.fem.form(ctx.dt * r * ufl.dot(m, C * m) * dx)
        B = _assembled(dolfinx.fem.form(r * ufl.div(u) * dx))
        volumes = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(r * dx))
        volumes.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        volumes.scale(3.0)
        volumes.reciprocal()
        # The free dofs (1) and the Dirichlet ones (0), to leave the latter's rows and
        # columns out of the products.
        self.free = B.createVecRight()
        self.free.set(1.0)
        owned = self.free.getLocalSize()
        for bc in bcs:
            dofs, first_ghost = bc.dof_indices()
            self.free.array[dofs[:first_ghost][dofs[:first_ghost] < owned]] = 0.0
        B.diagonalScale(volumes, None)
        self.Y = B
        self.G = dolfinx.fem.petsc.create_matrix(self._G)
        self.H = dolfinx.fem.petsc.create_matrix(self._H)
        self.k = dolfinx.fem.petsc.create_vector(self._k)
        self.full = self.matrix = None
        self._values, self._shift = self.free.duplicate(), self.free.duplicate()

    def update(self) -> None:
        """The products at the material's current tangent (after its update_tangent):
        `full`, for the residual's lifting of Dirichlet values, and `matrix`, without the
        Dirichlet rows and columns, for the Jacobian."""
        for matrix, form in ((self.G, self._G), (self.H, self._H)):
            matrix.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(matrix, form)
            matrix.assemble()
        with self.k.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(self.k, self._k)
        self.k.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        same = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
        if self.full is None:  # the products' patterns, made once
            self._kY = self.Y.copy()
            self.full = self.G.transposeMatMult(self.Y)
            self._other = self.Y.transposeMatMult(self._kY)
            self.matrix = self.full.duplicate()
        self.Y.copy(self._kY, same)
        self._kY.diagonalScale(self.k, None)
        self._kY.axpy(1.0, self.H, same)
        self.G.transposeMatMult(self.Y, result=self.full)
        self.Y.transposeMatMult(self._kY, result=self._other)
        self.full.axpy(1.0, self._other, same)
        self.full.copy(self.matrix, same)
        self.matrix.diagonalScale(self.free, self.free)

    def add_to(self, matrix) -> None:
        """matrix += the products (an assembled Jacobian of the same step)."""
        matrix.axpy(1.0, self.matrix, PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)

    def lift(self, b, x, bcs, scale: float) -> None:
        """b -= scale * products (g - x) on the Dirichlet dofs: the share of the residual's
        lifting (dolfinx apply_lifting) that the UFL Jacobian form does not hold."""
        self._values.set(0.0)
        compat.set_bc(self._values, bcs, x, 1.0)
        self.full.mult(self._values, self._shift)
        b.axpy(-scale, self._shift)

    def mult_add(self, x, y) -> None:
        """y += the products times x (the matrix-free Jacobian's share)."""
        self.matrix.multAdd(x, y, y)


def _assembled(form):
    matrix = dolfinx.fem.petsc.assemble_matrix(form)
    matrix.assemble()
    return matrix

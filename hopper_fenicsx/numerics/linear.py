"""The linear algebra under the step solver: the project's LU (MUMPS and its controls), the
algebraic multigrid choice and its near-nullspace (the rigid-body modes), a count of the
numeric factorisations PETSc makes, and the matrix-free Jacobian action that GMRES applies
with `solver.linear = "krylov"`."""
from __future__ import annotations

import dolfinx.fem.petsc
import numpy as np
from petsc4py import PETSc

from hopper_fenicsx.platform import compat

# MUMPS's integer controls for every LU of the project (the step solver's, the tie
# predictor's, the benchmarks' floor). ICNTL(8) = 0: no row and column scaling before the
# factorisation; the rows are already of one scale (measurements: docs/performance.md).
MUMPS_ICNTL = {8: 0}


def direct_lu(pc) -> None:
    """Make `pc` (its operators set) the project's LU: MUMPS with MUMPS_ICNTL, for a KSP
    outside the step solver's options database (the tie predictor, the benchmarks)."""
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    pc.setFactorSetUpSolverType()
    factor = pc.getFactorMatrix()
    for key, value in MUMPS_ICNTL.items():
        factor.setMumpsIcntl(key, value)



class _FactorisationCounter:
    """Numeric LU/Cholesky factorisations, as PETSc's own log counts them."""

    def __init__(self):
        PETSc.Log.begin()
        self.events = [PETSc.Log.Event(name) for name in ("MatLUFactorNum", "MatCholFctrNum")]
        self._base = self._total()

    def _total(self) -> int:
        return sum(int(e.getPerfInfo()["count"]) for e in self.events)

    def count(self) -> int:
        """Factorisations since this counter was made (an earlier solver's do not count)."""
        return self._total() - self._base


def amg_preconditioner() -> str:
    """The algebraic multigrid `solver.linear = "amg"` uses: "ml" where PETSc was built
    with Trilinos ML, else PETSc's own "gamg"."""
    return "ml" if PETSc.Sys.hasExternalPackage("ml") else "gamg"


def smooth_finest_level_by_sor(ksp) -> None:
    """Set up the multigrid of `ksp` (its operators set) and smooth its finest level by
    symmetric Gauss-Seidel (Richardson/SOR), the coarser ones keeping Chebyshev/Jacobi;
    nothing unless the preconditioner is GAMG.

    At a wall node the penalty ties the node's components along the wall's normal, which
    need not lie along an axis: point Jacobi smooths nothing there in the wall's plane
    (GAMG with Chebyshev/Jacobi on the 3-D silo: no convergence in 300 GMRES iterations;
    with this, 31), while Gauss-Seidel sweeps through the node. The coarse levels cannot
    take SOR: the six modes leave singular aggregates there, zero pivots to it."""
    pc = ksp.getPC()
    if pc.getType() != "gamg":
        return
    pc.setUp()
    levels = pc.getMGLevels()
    if levels < 2:
        return
    smoother = pc.getMGSmoother(levels - 1)
    if smoother.getPC().getType() != "sor":
        smoother.setType("richardson")
        smoother.getPC().setType("sor")


def _rigid_motions(x: np.ndarray, gdim: int) -> list[np.ndarray]:
    """The rigid velocities at points x (N, 3) as (N, gdim) arrays: the translations, then
    the rotations about the origin (about z in 2-D; about z, x and y in 3-D)."""
    motions = []
    for k in range(gdim):
        values = np.zeros((len(x), gdim))
        values[:, k] = 1.0
        motions.append(values)
    # (i, j): the rotation in the x_i x_j plane, v_i = -x_j, v_j = x_i
    for i, j in ((0, 1),) if gdim == 2 else ((0, 1), (1, 2), (2, 0)):
        values = np.zeros((len(x), gdim))
        values[:, i], values[:, j] = -x[:, j], x[:, i]
        motions.append(values)
    return motions


def rigid_body_modes(V) -> PETSc.NullSpace:
    """The rigid motions (in 2-D two translations and the rotation, in 3-D three of each) as
    orthonormal vectors of V: what an elasticity-like operator's smallest eigenvectors look
    like, which algebraic multigrid needs to build its coarse spaces."""
    index_map, bs = V.dofmap.index_map, V.dofmap.index_map_bs
    owned = index_map.size_local
    x = V.tabulate_dof_coordinates()[:owned]
    modes = []
    for values in _rigid_motions(x, bs):
        vec = PETSc.Vec().createMPI((owned * bs, PETSc.DECIDE), bsize=bs,
                                    comm=V.mesh.comm)
        vec.array[:] = values.ravel()  # a copy: the vector owns its memory
        modes.append(vec)
    # Gram-Schmidt: NullSpace wants orthonormal vectors
    for i, vec in enumerate(modes):
        for other in modes[:i]:
            vec.axpy(-vec.dot(other), other)
        vec.normalize()
    space = PETSc.NullSpace().create(vectors=modes, comm=V.mesh.comm)
    for vec in modes:
        vec.destroy()
    return space


class JacobianAction:
    """The current iterate's Jacobian as a matrix-free PETSc operator (a python Mat context).

    y = J x is assembled from the linearised form's action, at a vector assembly's cost and
    without a matrix: the Krylov iterations of `solver.linear = "krylov"` apply the exact
    Jacobian while the preconditioner keeps the step's frozen factorisation. Dirichlet dofs
    act as identity rows and columns, as in the assembled matrix.
    """

    def __init__(self, problem):
        self.direction = dolfinx.fem.Function(problem.ctx.V)
        self.form = problem.jacobian_action_form(self.direction)
        self.volumetric = problem.volumetric  # B-bar's cell-mean block, or None
        owned = [bc.dof_indices() for bc in problem.bcs]
        self.fixed = np.unique(np.concatenate(
            [dofs[:first_ghost] for dofs, first_ghost in owned] or [np.zeros(0, np.int32)]))

    def mult(self, mat, x, y):
        direction = compat.petsc_vec(self.direction)
        x.copy(direction)
        direction.array_w[self.fixed] = 0.0
        self.direction.x.scatter_forward()
        with y.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(y, self.form)
        y.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self.volumetric is not None:
            self.volumetric.mult_add(x, y)
        y.array_w[self.fixed] = x.array_r[self.fixed]


"""Everything that differs between Debian 12's dolfinx 0.5 and Debian 13's dolfinx 0.9.

The rest of the package imports dolfinx names through here when their spelling changed
between the two releases; nothing else in the package tests the version.
"""
from __future__ import annotations

import logging

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.io
import dolfinx.io.gmshio
import dolfinx.mesh
import numpy as np
import ufl

DOLFINX_VERSION = dolfinx.__version__
_MAJOR_MINOR = tuple(int(p) for p in DOLFINX_VERSION.split(".")[:2])
LEGACY = _MAJOR_MINOR < (0, 7)  # 0.5/0.6 API: ufl elements, FunctionSpace(mesh, ...)

# FFCx/UFL log at INFO, and the C build of each form (setuptools) logs to the root logger,
# resetting its level: a filter on the root logger survives that and keeps runs quiet.
for _name in ("FFCX", "UFL", "ffcx", "ufl"):
    logging.getLogger(_name).setLevel(logging.WARNING)
logging.getLogger().addFilter(lambda record: record.levelno >= logging.WARNING)

if not LEGACY:
    import basix.ufl


def vector_space(mesh, degree: int):
    """Continuous Lagrange vector space of the mesh's geometric dimension."""
    if LEGACY:
        return dolfinx.fem.VectorFunctionSpace(mesh, ("Lagrange", degree))
    return dolfinx.fem.functionspace(mesh, ("Lagrange", degree, (mesh.geometry.dim,)))


def scalar_space(mesh, family: str, degree: int):
    if LEGACY:
        return dolfinx.fem.FunctionSpace(mesh, (family, degree))
    return dolfinx.fem.functionspace(mesh, (family, degree))


def tensor_dg_space(mesh, degree: int, size: int):
    """Discontinuous vector space with `size` components, for projected stresses."""
    if LEGACY:
        element = ufl.VectorElement("DG", mesh.ufl_cell(), degree, dim=size)
        return dolfinx.fem.FunctionSpace(mesh, element)
    return dolfinx.fem.functionspace(mesh, ("DG", degree, (size,)))


def quadrature_space(mesh, degree: int, size: int):
    """Quadrature space with `size` values per point (size 1 gives a scalar space)."""
    if LEGACY:
        cell = mesh.ufl_cell()
        if size == 1:
            element = ufl.FiniteElement("Quadrature", cell, degree, quad_scheme="default")
        else:
            element = ufl.VectorElement("Quadrature", cell, degree, dim=size,
                                        quad_scheme="default")
        return dolfinx.fem.FunctionSpace(mesh, element)
    shape = () if size == 1 else (size,)
    element = basix.ufl.quadrature_element(mesh.basix_cell(), value_shape=shape,
                                           scheme="default", degree=degree)
    return dolfinx.fem.functionspace(mesh, element)


def interpolation_points(space) -> np.ndarray:
    """Reference interpolation points of a (Basix) Lagrange space."""
    points = space.element.interpolation_points
    return points() if callable(points) else points


def quadrature_points(mesh, degree: int) -> np.ndarray:
    """Reference points of the default rule, the ones a quadrature space of `degree` uses."""
    import basix
    cell = getattr(basix.CellType, mesh.topology.cell_name())
    points, _ = basix.make_quadrature(cell, degree)
    return points


def quadrature_weights(mesh, degree: int) -> np.ndarray:
    """Reference weights of the default rule, in the order of `quadrature_points`."""
    import basix
    cell = getattr(basix.CellType, mesh.topology.cell_name())
    _, weights = basix.make_quadrature(cell, degree)
    return np.asarray(weights)


def cell_dofs(space) -> np.ndarray:
    """The dofmap as an array (local cells incl. ghosts, dofs per cell) of block indices
    (0.5 keeps it in an AdjacencyList, 0.9 in an array)."""
    dofs = space.dofmap.list
    dofs = np.asarray(dofs.array if hasattr(dofs, "array") else dofs)
    index_map = space.mesh.topology.index_map(space.mesh.topology.dim)
    return dofs.reshape(index_map.size_local + index_map.num_ghosts, -1)


def quadrature_values(expression, space, components: int | None = None) -> np.ndarray:
    """An Expression's values at the quadrature points of `space`, in its dof order:
    shape (local dofs incl. ghosts, block size, or `components` values per point).
    Interpolation into a quadrature space is not available in 0.5, so the cells' values
    are placed through the dofmap."""
    mesh = space.mesh
    index_map = mesh.topology.index_map(mesh.topology.dim)
    cells = np.arange(index_map.size_local + index_map.num_ghosts, dtype=np.int32)
    values = eval_expression(expression, mesh, cells)
    dofs = space.dofmap.list
    dofs = np.asarray(dofs.array if hasattr(dofs, "array") else dofs).reshape(len(cells), -1)
    bs = components or space.dofmap.index_map_bs
    out = np.empty((dofs.max() + 1 if dofs.size else 0, bs))
    out[dofs.ravel()] = values.reshape(-1, bs)
    return out


def interpolate_quadrature(function, expression) -> None:
    """function <- expression at the quadrature points of every local cell (ghosts too)."""
    values = quadrature_values(expression, function.function_space)
    function.x.array[:values.size] = values.ravel()


def eval_expression(expression, mesh, cells: np.ndarray) -> np.ndarray:
    if LEGACY:
        return expression.eval(cells)
    return expression.eval(mesh, cells)


def petsc_vec(function):
    """The PETSc vector that shares memory with a Function's array."""
    if LEGACY:
        return function.vector
    return function.x.petsc_vec


def read_msh(path: str, comm, gdim: int = 2):
    """(mesh, cell_tags, facet_tags) of a gmsh file of dimension `gdim` (2, or 3 for the
    tetrahedra of mesh.geometry_3d), read on rank 0 and distributed.

    dolfinx 0.5.2's read_from_msh is broken (it returns an undefined name), so both
    versions go through model_to_mesh.
    """
    import gmsh
    if comm.rank == 0:
        gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
    # Cells that share a facet with another rank are ghosted (0.5's default, 0.9 needs it
    # asked for): interior-facet integrals such as the stress convection's upwind flux then
    # see both sides of a facet on the process boundary.
    options = {} if LEGACY else {"partitioner": dolfinx.mesh.create_cell_partitioner(
        dolfinx.mesh.GhostMode.shared_facet)}
    try:
        mesh, cell_tags, facet_tags = dolfinx.io.gmshio.model_to_mesh(
            gmsh.model, comm, 0, gdim=gdim, **options)[:3]
    finally:
        if comm.rank == 0:
            gmsh.finalize()
    return mesh, cell_tags, facet_tags


def set_bc(b, bcs, x0=None, scale: float = 1.0):
    """b <- scale (g - x0) on Dirichlet dofs, positional so both keyword spellings work."""
    if x0 is None:
        dolfinx.fem.petsc.set_bc(b, bcs)
    else:
        dolfinx.fem.petsc.set_bc(b, bcs, x0, scale)


def apply_lifting(b, forms, bcs, x0, scale: float):
    dolfinx.fem.petsc.apply_lifting(b, forms, bcs, x0, scale)


def xdmf_file(comm, path: str, mode: str = "w"):
    return dolfinx.io.XDMFFile(comm, str(path), mode)


def unused_petsc_options() -> list[str] | None:
    """Names (without the dash) in PETSc's global options database that no object has
    read yet; None where this cannot be told. petsc4py (3.18 and 3.22) does not wrap
    PetscOptionsLeftGet, so it is called through ctypes on the libpetsc already loaded
    into this process (PetscInt is 32-bit in both Debians' builds)."""
    import ctypes
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "/libpetsc" in line}
        path = next(p for p in sorted(paths) if ".so" in p)
        lib = ctypes.CDLL(path)
        count = ctypes.c_int(0)
        names = ctypes.POINTER(ctypes.c_char_p)()
        values = ctypes.POINTER(ctypes.c_char_p)()
        if lib.PetscOptionsLeftGet(None, ctypes.byref(count), ctypes.byref(names),
                                   ctypes.byref(values)):
            return None
        left = [names[i].decode() for i in range(count.value)]
        lib.PetscOptionsLeftRestore(None, ctypes.byref(count), ctypes.byref(names),
                                    ctypes.byref(values))
        return left
    except (OSError, StopIteration, AttributeError, ValueError):
        return None

"""A scene's mesh, from file to dolfinx: the .msh to read (a stored or user file, or one
gmsh writes now from the bin-hopper, a polygon or the user's script), its boundary names
checked against the scene's, and the mesh read and distributed.

`mesh.geometry` holds the gmsh geometries this writes; `model.problem` takes what `read`
returns, so a scene's data goes scene -> mesh -> model once.
"""
from __future__ import annotations

import importlib.util
import math
import shutil
import tempfile
import typing
from pathlib import Path

import numpy as np
from mpi4py import MPI

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.mesh.geometry import check_msh, physical_names, write_msh, write_polygon_msh
from hopper_fenicsx.scene.geometry import LENGTH_RANGE, MAX_CELLS
from hopper_fenicsx.platform import compat


def prepare_mesh_file(scene, workdir: Path | None = None) -> Path:
    """The .msh to read: a stored or user mesh, or one gmsh writes now (rank 0 only)."""
    path = scene.mesh_path()
    if path is not None:
        if not path.is_file():
            raise SceneError("mesh.file", f"no mesh file {path}")
        if scene.mesh.file:  # a user's file (the stored meshes are known to be whole)
            problem = check_msh(path)
            if problem:
                raise SceneError("mesh.file", f"{path.name} is not a readable gmsh mesh: "
                                 f"{problem}")
        return path
    target = Path(workdir or tempfile.mkdtemp(prefix="hopper-mesh-")) / "mesh.msh"
    try:
        if scene.mesh.polygon:
            write_polygon_msh(scene.mesh.polygon, scene.mesh.edges, scene.mesh.size, target)
        elif scene.mesh.script:
            _mesh_from_script(Path(scene.base_dir) / scene.mesh.script, target,
                              scene.mesh.arguments)
        elif getattr(scene.geometry, "model", None) == "3d":
            from hopper_fenicsx.mesh.geometry_3d import write_msh_3d
            write_msh_3d(scene.geometry, target)
        else:
            write_msh(scene.geometry, target)
    except BaseException:
        if workdir is None:  # the temporary folder made here for a mesh that failed
            shutil.rmtree(target.parent, ignore_errors=True)
        raise
    return target


def _one_line(error: Exception) -> str:
    return f"{type(error).__name__}: {' '.join(str(error).split())}"


def _mesh_from_script(script: Path, target: Path, parameters: dict) -> None:
    """Mesh the model that `script`'s build_model(**parameters) makes. The script is the
    user's code: whatever it raises is reported as a scene error on mesh.script, in one
    line, not as a traceback."""
    if not script.exists():
        raise SceneError("mesh.script", f"no script {script}")
    spec = importlib.util.spec_from_file_location("hopper_mesh_script", script)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as error:
        raise SceneError("mesh.script", f"{script} fails to import: "
                         f"{_one_line(error)}") from None
    if not hasattr(module, "build_model"):
        raise SceneError("mesh.script", f"{script} defines no build_model()")
    import gmsh
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NoPopup", 1)  # never ask (it waited on stdin)
        try:
            module.build_model(**parameters)
        except Exception as error:
            raise SceneError("mesh.script", f"build_model() of {script.name} raised "
                             f"{_one_line(error)}") from None
        field_name = "mesh.parameters" if parameters else "mesh.script"
        _check_script_extent(script, field_name)
        try:
            gmsh.model.mesh.generate(2)
        except Exception as error:
            raise SceneError("mesh.script", f"gmsh cannot mesh the model of {script.name}: "
                             f"{_one_line(error)}") from None
        triangles = sum(len(tags) for tags in gmsh.model.mesh.getElements(2)[1])
        if triangles > MAX_CELLS:
            raise SceneError(field_name, f"the model of {script.name} meshes into {triangles} "
                             f"cells (limit {MAX_CELLS:.0e})")
        gmsh.write(str(target))
    finally:
        gmsh.finalize()


def _check_script_extent(script: Path, field_name: str) -> None:
    """Before gmsh meshes a script's model: its extent within geometry.LENGTH_RANGE (a
    model 1e308 m wide crashed the process minutes later), and a floor on the cell size,
    the uniform size that would make MAX_CELLS cells over its bounding box, so that
    meshing ends in bounded time; the mesh is then refused if it has more than MAX_CELLS."""
    import gmsh
    x0, y0, _, x1, y1, _ = gmsh.model.getBoundingBox(-1, -1)
    low, high = LENGTH_RANGE
    corners = (x0, y0, x1, y1)
    if not all(np.isfinite(corners)) or max(map(abs, corners)) > high \
            or not low <= min(x1 - x0, y1 - y0):
        raise SceneError(field_name, f"the model of {script.name} spans [{x0:.3g}, "
                         f"{x1:.3g}] x [{y0:.3g}, {y1:.3g}] m; coordinates lie within "
                         f"+-{high:g} m and a body spans at least {low:g} m each way")
    floor = float(np.sqrt(2.3 * (x1 - x0) * (y1 - y0) / MAX_CELLS))
    gmsh.option.setNumber("Mesh.MeshSizeMin", floor)
    gmsh.model.mesh.generate(1)  # cheap: the boundary's edges show the sizes asked for
    smallest = math.inf
    tags, xyz, _ = gmsh.model.mesh.getNodes(-1, -1, includeBoundary=True)
    coords = dict(zip(tags, np.asarray(xyz).reshape(-1, 3)))
    for node_tags in gmsh.model.mesh.getElements(1)[2]:
        pairs = np.asarray(node_tags).reshape(-1, 2)
        if len(pairs):
            a = np.array([coords[t] for t in pairs[:, 0]])
            b = np.array([coords[t] for t in pairs[:, 1]])
            smallest = min(smallest, float(np.linalg.norm(a - b, axis=1).min()))
    if smallest < 1.01 * floor:
        raise SceneError(field_name, f"the model of {script.name} asks for cells down to "
                         f"{floor:.3g} m or smaller, which would make more than "
                         f"{MAX_CELLS:.0e} cells")


def mesh_dimension(names: dict) -> int:
    """The cells' dimension of a mesh file from its physical groups: 3 where it has a volume
    group, else 2 (a plane file is plane whether or not it names its surface)."""
    return 3 if any(dim == 3 for dim, _ in names.values()) else 2


def check_mesh_names(scene, mesh_file: Path) -> dict:
    """Physical name -> facet tag for every boundary the scene names; SceneError if absent."""
    names = physical_names(mesh_file)
    facet_dim = mesh_dimension(names) - 1
    ids = {}
    for name in scene.boundaries:
        if name not in names or names[name][0] != facet_dim:
            lines = sorted(n for n, (dim, _) in names.items() if dim == facet_dim)
            raise SceneError(f"boundaries.{name}",
                             f"the mesh {mesh_file.name} has no boundary named '{name}' "
                             f"(it has: {', '.join(lines) or 'none'})")
        ids[name] = names[name][1]
    return ids


class SceneMesh(typing.NamedTuple):
    """What a Problem is built on: the file, its boundaries' facet tags, the mesh."""
    file: Path
    boundary_ids: dict
    mesh: typing.Any
    facet_tags: typing.Any


def read(scene, comm=MPI.COMM_WORLD, mesh_file: Path | None = None, mesh=None) -> SceneMesh:
    """The scene's mesh, read collectively from `mesh_file` (made now if None: rank 0 meshes,
    every rank reads, the temporary file goes). `mesh`: (mesh, facet_tags) read from
    `mesh_file` already, taken as it is. An axisymmetric section must lie at x = r >= 0."""
    made = mesh_file is None and scene.mesh_path() is None  # a temporary gmsh file
    if mesh_file is None:
        mesh_file = prepare_mesh_file(scene) if comm.rank == 0 else None
        mesh_file = comm.bcast(mesh_file, root=0)
    mesh_file = Path(mesh_file)
    boundary_ids = check_mesh_names(scene, mesh_file)
    if mesh is None:
        gdim = mesh_dimension(physical_names(mesh_file))
        mesh = compat.read_msh(mesh_file, comm, gdim=gdim)[::2]
    if made:  # read by every rank: the temporary folder this made goes
        comm.Barrier()
        if comm.rank == 0:
            shutil.rmtree(mesh_file.parent, ignore_errors=True)
    domain, facet_tags = mesh
    if scene.geometry.axisymmetric:  # a mesh file's: a polygon's is checked by the scene
        x = domain.geometry.x[:, 0]
        lowest = comm.allreduce(float(x.min(initial=np.inf)), op=MPI.MIN)
        span = comm.allreduce(float(np.abs(x).max(initial=0.0)), op=MPI.MAX)
        if lowest < -1e-9 * span:
            raise SceneError("geometry.model", "an axisymmetric section lies at x = r >= 0 "
                             f"(x is the radius); the mesh reaches x = {lowest:g}")
    tdim = domain.topology.dim
    domain.topology.create_connectivity(tdim - 1, tdim)
    return SceneMesh(mesh_file, boundary_ids, domain, facet_tags)


def remove_made_mesh(scene, mesh_file: Path, comm) -> None:
    """A mesh made for this run (not a stored or user file) goes with it."""
    if comm.rank == 0 and scene.mesh_path() is None and \
            mesh_file.parent.name.startswith("hopper-mesh-"):
        shutil.rmtree(mesh_file.parent, ignore_errors=True)

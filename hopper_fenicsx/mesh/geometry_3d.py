"""gmsh (OpenCASCADE) meshes of a three-dimensional silo (`scene.geometry_3d.Silo3D`),
with fixed physical tags and deterministic options, and the check that a file is one.

Physical groups (fixed tags; the 2-D boundary tags, symmetry's 5 unused, floor's 6 new)::

    dim 3: granular = 1
    dim 2: bin_wall = 1, hopper_wall = 2, outlet = 3, top = 4, floor = 6

Write one with::

    /usr/bin/python3 -m hopper_fenicsx.mesh.geometry_3d OUT.msh [key=value ...]
"""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from hopper_fenicsx.mesh.geometry import BOUNDARY_TAGS, GRANULAR_TAG, _gmsh, \
    _gmsh_initialized, physical_names
from hopper_fenicsx.scene.geometry_3d import ROLES_3D, Silo3D

#: Physical tags of the boundary surfaces (dim 2): the 2-D tags, and 6 for the floor.
BOUNDARY_TAGS_3D = {**{r: BOUNDARY_TAGS[r] for r in ROLES_3D if r in BOUNDARY_TAGS},
                    "floor": 6}

OPTIONS = {
    "Mesh.MeshSizeFromPoints": 0,
    "Mesh.MeshSizeFromCurvature": 0,
    "Mesh.MeshSizeExtendFromBoundary": 0,
    "Mesh.Algorithm": 6,  # Frontal-Delaunay on the surfaces
    "Mesh.Algorithm3D": 1,  # Delaunay in the volume
    "Mesh.ElementOrder": 1,
    "Mesh.RecombineAll": 0,
    "Mesh.RandomSeed": 1,
    "General.NumThreads": 1,  # threads would make the node order vary from run to run
    "Mesh.SaveAll": 0,
}


def expected_names(silo: Silo3D) -> dict[str, tuple[int, int]]:
    """The physical names -> (dim, tag) a mesh of `silo` has."""
    names = {"granular": (3, GRANULAR_TAG)}
    names.update({role: (2, BOUNDARY_TAGS_3D[role]) for role in silo.roles})
    return names


def _ring(occ, silo: Silo3D, x: float, z: float, width: float, depth: float) -> int:
    """A closed wire at height z centred on (x, 0): a circle or a rectangle. A circle
    starts on its +x point, so the loft's generators join equal angles."""
    if silo.is_round:
        return occ.addWire([occ.addCircle(x, 0.0, z, 0.5 * width)])
    corners = [(x + sx * 0.5 * width, sy * 0.5 * depth)
               for sx, sy in ((1, -1), (1, 1), (-1, 1), (-1, -1))]
    points = [occ.addPoint(px, py, z) for px, py in corners]
    return occ.addWire([occ.addLine(points[i], points[(i + 1) % 4]) for i in range(4)])


def _add_solids(occ, silo: Silo3D) -> list[tuple[int, int]]:
    """The bin, and the hopper below it (a ruled loft from the outlet's rim to the bin's
    bottom rim) or the orifice's face on the floor; not yet fragmented."""
    H, F, e = silo.hopper_height, silo.fill_height, silo.outlet_offset
    a, b = silo.bin_width, silo.depth
    if silo.is_round:
        bin_ = occ.addCylinder(0.0, 0.0, H, 0.0, 0.0, F, 0.5 * a)
    else:
        bin_ = occ.addBox(-0.5 * a, -0.5 * b, H, a, b, F)
    if silo.flat:
        w, d = silo.outlet_width, silo.outlet_y
        if silo.is_round:
            orifice = occ.addDisk(e, 0.0, 0.0, 0.5 * w, 0.5 * w)
        else:
            orifice = occ.addRectangle(e - 0.5 * w, -0.5 * d, 0.0, w, d)
        return [(3, bin_), (2, orifice)]
    wires = [_ring(occ, silo, e, 0.0, silo.outlet_width, silo.outlet_y),
             _ring(occ, silo, 0.0, H, a, b)]
    hopper = occ.addThruSections(wires, -1, True, True)  # positional: 4.8's signature
    return [(3, bin_)] + list(hopper)


def _classify(gmsh, silo: Silo3D) -> dict[str, list[int]]:
    """Role -> exterior surfaces, told by where they lie: horizontal at the top or on
    z = 0 (inside the outlet's box: the outlet, else the floor), else a wall above the
    transition (bin) or below it (hopper)."""
    tol = 1e-6 * max(silo.bin_width, silo.top_z)
    e, w, d = silo.outlet_offset, silo.outlet_width, silo.outlet_y
    volumes = gmsh.model.getEntities(3)
    surfaces = gmsh.model.getBoundary(volumes, combined=True, oriented=False)
    roles = {role: [] for role in silo.roles}
    for _, tag in surfaces:
        x0, y0, z0, x1, y1, z1 = gmsh.model.getBoundingBox(2, abs(tag))
        if z1 - z0 < tol and abs(z0 - silo.top_z) < tol:
            role = "top"
        elif z1 - z0 < tol and abs(z0) < tol:
            inside = (x0 > e - 0.5 * w - tol and x1 < e + 0.5 * w + tol
                      and y0 > -0.5 * d - tol and y1 < 0.5 * d + tol)
            role = "outlet" if inside else "floor"
        else:
            role = "bin_wall" if z0 > silo.transition_z - tol else "hopper_wall"
        roles[role].append(abs(tag))
    return roles


def _rims(gmsh, silo: Silo3D, roles: dict) -> list[int]:
    """The curves to refine at: the outlet's rim and the bin wall's bottom rim (the
    transition, or the floor's edge)."""
    tol = 1e-6 * max(silo.bin_width, silo.top_z)
    curves = set()
    for role in ("outlet", "bin_wall"):
        for _, tag in gmsh.model.getBoundary([(2, s) for s in roles[role]], combined=False,
                                             oriented=False):
            z0, z1 = gmsh.model.getBoundingBox(1, abs(tag))[2::3]
            if abs(z0 - silo.transition_z) < tol and abs(z1 - silo.transition_z) < tol \
                    or role == "outlet":
                curves.add(abs(tag))
    return sorted(curves)


def _size_field(gmsh, silo: Silo3D, rims: list[int]) -> None:
    """mesh_size * outlet_refinement on the rims, growing linearly to mesh_size half a
    bin width away (as in 2-D)."""
    h, r = silo.mesh_size, silo.outlet_refinement
    mf = gmsh.model.mesh.field
    distance = mf.add("Distance")
    mf.setNumbers(distance, "CurvesList", rims)
    longest = max(gmsh.model.occ.getMass(1, c) for c in rims)
    samples = max(20, int(math.ceil(4 * longest / (h * r))))
    try:  # gmsh 4.8 calls it NumPointsPerCurve, later ones Sampling
        mf.setNumber(distance, "Sampling", samples)
    except Exception:
        mf.setNumber(distance, "NumPointsPerCurve", samples)
    threshold = mf.add("Threshold")
    mf.setNumber(threshold, "InField", distance)
    mf.setNumber(threshold, "SizeMin", h * r)
    mf.setNumber(threshold, "SizeMax", h)
    mf.setNumber(threshold, "DistMin", 0.0)
    mf.setNumber(threshold, "DistMax", 0.5 * silo.bin_width)
    mf.setAsBackgroundMesh(threshold)


def build_model_3d(silo: Silo3D, name: str = "silo_3d", verbose: bool = False) -> None:
    """Build `silo` as the current gmsh model `name` (gmsh initialised): the solids
    fragmented so that bin and hopper share the transition's face, the physical groups,
    the size field and the meshing options. Does not mesh."""
    gmsh = _gmsh()
    gmsh.option.setNumber("General.Terminal", 1 if verbose else 0)
    gmsh.model.add(name)
    occ = gmsh.model.occ
    pieces = _add_solids(occ, silo)
    occ.fragment(pieces[:1], pieces[1:])
    occ.synchronize()
    volumes = [tag for _, tag in gmsh.model.getEntities(3)]
    gmsh.model.addPhysicalGroup(3, volumes, GRANULAR_TAG)
    gmsh.model.setPhysicalName(3, GRANULAR_TAG, "granular")
    roles = _classify(gmsh, silo)
    for role, tags in roles.items():
        if not tags:
            raise RuntimeError(f"the silo's model has no {role} surface")
        gmsh.model.addPhysicalGroup(2, tags, BOUNDARY_TAGS_3D[role])
        gmsh.model.setPhysicalName(2, BOUNDARY_TAGS_3D[role], role)
    _size_field(gmsh, silo, _rims(gmsh, silo, roles))
    for key, value in OPTIONS.items():
        gmsh.option.setNumber(key, value)


def is_silo_mesh(path, silo: Silo3D | None = None) -> bool:
    """Whether `path` is a mesh write_msh_3d wrote: an ASCII .msh whose physical names
    are a 3-D silo's (those of `silo`, if given)."""
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as handle:
            if handle.readline().strip() != "$MeshFormat":
                return False
        names = physical_names(path)
    except (OSError, ValueError, StopIteration):
        return False
    if silo is not None:
        return names == expected_names(silo)
    tags = {"granular": (3, GRANULAR_TAG), **{r: (2, t) for r, t in BOUNDARY_TAGS_3D.items()}}
    return names.get("granular") == tags["granular"] and \
        all(tags.get(name) == value for name, value in names.items())


def write_msh_3d(silo: Silo3D, path, verbose: bool = False) -> Path:
    """Mesh `silo` into tetrahedra and write it to `path` (ASCII .msh 4.1). Refuses
    (FileExistsError) to replace a file that is not a silo mesh this wrote; writes to a
    temporary file beside it and renames it, so a failure leaves `path` as it was. Leaves
    a caller's gmsh session (its current model, its terminal setting) as it was."""
    path = Path(path)
    if path.exists() and not (path.is_file() and is_silo_mesh(path)):
        raise FileExistsError(f"{path} exists and is not a 3-D silo mesh; not replaced")
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial.msh")
    gmsh = _gmsh()
    owns = not _gmsh_initialized()
    if owns:
        gmsh.initialize(readConfigFiles=False)
    try:
        terminal = gmsh.option.getNumber("General.Terminal")
        caller_model = gmsh.model.getCurrent()
        try:
            build_model_3d(silo, name=path.stem, verbose=verbose)
            gmsh.model.mesh.generate(3)
            gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
            gmsh.option.setNumber("Mesh.Binary", 0)
            gmsh.write(str(partial))
            os.replace(partial, path)
        finally:
            if partial.exists():
                partial.unlink()
            gmsh.model.remove()
            if not owns:
                if caller_model in gmsh.model.list():
                    gmsh.model.setCurrent(caller_model)
                gmsh.option.setNumber("General.Terminal", terminal)
    finally:
        if owns:
            gmsh.finalize()
    return path


def main(argv=None) -> int:
    """Write one 3-D silo mesh: OUT.msh, then the Silo3D fields as key=value."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0].startswith("-"):
        print(__doc__.strip().splitlines()[-1].strip())
        return 2
    table = {}
    for item in argv[1:]:
        key, _, value = item.partition("=")
        try:
            table[key] = float(value)
        except ValueError:
            table[key] = value
    print(write_msh_3d(Silo3D.from_table(table), argv[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

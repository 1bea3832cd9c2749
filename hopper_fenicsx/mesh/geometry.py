"""gmsh geometries: the parametrised bin-hopper (`scene.geometry.BinHopper`) and a
scene's own polygon, meshed with fixed physical tags, and the checks of a mesh file's names.

Physical groups (fixed tags)::

    dim 2: granular = 1
    dim 1: bin_wall = 1, hopper_wall = 2, outlet = 3, top = 4, symmetry = 5

Regenerate the default meshes with::

    /usr/bin/python3 -m hopper_fenicsx.mesh.geometry --out meshes
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from hopper_fenicsx.scene.geometry import (  # noqa: F401  (re-exported: the mesh's parameters)
    DEFAULT_MESHES, MAX_CELLS, MODELS, BinHopper, estimated_cells)

#: Physical tag of the fill region (dim 2).
GRANULAR_TAG = 1
#: Physical tags of the boundary lines (dim 1).
BOUNDARY_TAGS = {
    "bin_wall": 1,
    "hopper_wall": 2,
    "outlet": 3,
    "top": 4,
    "symmetry": 5,
}


# --------------------------------------------------------------------------- gmsh


def _gmsh():
    import gmsh

    return gmsh


def _gmsh_initialized() -> bool:
    """Whether the gmsh API is initialised (gmsh 4.8 has no isInitialized)."""
    gmsh = _gmsh()
    probe = getattr(gmsh, "isInitialized", None)
    if probe is not None:
        return bool(probe())
    # gmsh 4.8: before the first initialize() the API answers with empty
    # values (the version string is ""); after finalize() it raises and prints
    # an error on the C side, which we silence.
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            try:
                return bool(gmsh.option.getString("General.Version"))
            except Exception:
                return False
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def build_model(geom: BinHopper, name: str = "bin_hopper", verbose: bool = False) -> None:
    """Build `geom` as the current gmsh model `name` (gmsh must be initialised).

    Adds the geometry (one plane surface), the physical groups and the mesh-size
    field, and fixes the meshing options so that meshing is deterministic.  Does
    not mesh.
    """
    gmsh = _gmsh()
    gmsh.option.setNumber("General.Terminal", 1 if verbose else 0)
    gmsh.model.add(name)
    geo = gmsh.model.geo

    B, w, H, T = geom.bin_width, geom.outlet_width, geom.hopper_height, geom.top_y
    e = geom.outlet_offset
    h = geom.mesh_size

    def point(x, y):
        return geo.addPoint(x, y, 0.0, h)

    def line(a, b):
        return geo.addLine(a, b)

    groups = {key: [] for key in BOUNDARY_TAGS}
    transition_points = []
    if geom.model == "full":
        p_ol, p_or = point(e - w / 2, 0.0), point(e + w / 2, 0.0)
        p_tr, p_top_r = point(B / 2, H), point(B / 2, T)
        p_top_l, p_tl = point(-B / 2, T), point(-B / 2, H)
        transition_points = [p_tr, p_tl]
        loop = [
            ("outlet", line(p_ol, p_or)),
            ("hopper_wall", line(p_or, p_tr)),
            ("bin_wall", line(p_tr, p_top_r)),
            ("top", line(p_top_r, p_top_l)),
            ("bin_wall", line(p_top_l, p_tl)),
            ("hopper_wall", line(p_tl, p_ol)),
        ]
    else:
        p_oc, p_or = point(0.0, 0.0), point(w / 2, 0.0)
        p_tr, p_top_r = point(B / 2, H), point(B / 2, T)
        p_top_c = point(0.0, T)
        transition_points = [p_tr]
        loop = [
            ("outlet", line(p_oc, p_or)),
            ("hopper_wall", line(p_or, p_tr)),
            ("bin_wall", line(p_tr, p_top_r)),
            ("top", line(p_top_r, p_top_c)),
            ("symmetry", line(p_top_c, p_oc)),
        ]
    for key, tag in loop:
        groups[key].append(tag)
    curve_loop = geo.addCurveLoop([tag for _, tag in loop])
    surface = geo.addPlaneSurface([curve_loop])
    geo.synchronize()

    gmsh.model.addPhysicalGroup(2, [surface], GRANULAR_TAG)
    gmsh.model.setPhysicalName(2, GRANULAR_TAG, "granular")
    for key, tags in groups.items():
        if tags:
            gmsh.model.addPhysicalGroup(1, tags, BOUNDARY_TAGS[key])
            gmsh.model.setPhysicalName(1, BOUNDARY_TAGS[key], key)

    # Size field: h * outlet_refinement on the outlet and at the transition
    # corners, growing linearly to h over a distance of half the bin width.
    mf = gmsh.model.mesh.field
    distance = mf.add("Distance")
    mf.setNumbers(distance, "CurvesList", groups["outlet"])
    mf.setNumbers(distance, "PointsList", transition_points)
    mf.setNumber(distance, "NumPointsPerCurve", max(20, int(math.ceil(4 * w / h))))
    threshold = mf.add("Threshold")
    mf.setNumber(threshold, "InField", distance)
    mf.setNumber(threshold, "SizeMin", h * geom.outlet_refinement)
    mf.setNumber(threshold, "SizeMax", h)
    mf.setNumber(threshold, "DistMin", 0.0)
    mf.setNumber(threshold, "DistMax", 0.5 * B)
    mf.setAsBackgroundMesh(threshold)

    options = {
        "Mesh.MeshSizeFromPoints": 0,
        "Mesh.MeshSizeFromCurvature": 0,
        "Mesh.MeshSizeExtendFromBoundary": 0,
        "Mesh.Algorithm": 6,  # Frontal-Delaunay
        "Mesh.ElementOrder": 1,
        "Mesh.RecombineAll": 0,
        "Mesh.RandomSeed": 1,
        "General.NumThreads": 1,
        "Mesh.SaveAll": 0,
    }
    for key, value in options.items():
        gmsh.option.setNumber(key, value)


def write_msh(geom: BinHopper, path, verbose: bool = False) -> Path:
    """Mesh `geom` and write it to `path` as an ASCII .msh (format 4.1).

    Initialises gmsh if it is not yet initialised (and then finalises it), and
    removes the model it built (restoring the caller's current model), so it can
    be called repeatedly.  Meshing options set by `build_model` stay set in a
    caller's session.  Returns the path.
    """
    path = Path(path)
    return _write_model(path, lambda: build_model(geom, name=path.stem, verbose=verbose))


def write_polygon_msh(vertices, edges, size: float, path) -> Path:
    """Mesh a simple polygon (a scene's mesh.polygon) with cells of about `size` and write
    it to `path`, as write_msh does: the surface is the physical group "body", edge i
    (vertex i to i + 1) the line group edges[i] (edges with one name form one group).
    gmsh stays non-interactive and quiet."""
    path = Path(path)

    def build():
        gmsh = _gmsh()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add(path.stem)
        geo = gmsh.model.geo
        points = [geo.addPoint(float(x), float(y), 0.0, float(size)) for x, y in vertices]
        n = len(points)
        lines = [geo.addLine(points[i], points[(i + 1) % n]) for i in range(n)]
        surface = geo.addPlaneSurface([geo.addCurveLoop(lines)])
        geo.synchronize()
        gmsh.model.addPhysicalGroup(2, [surface], 1)
        gmsh.model.setPhysicalName(2, 1, "body")
        for tag, name in enumerate(dict.fromkeys(edges), start=1):
            gmsh.model.addPhysicalGroup(1, [line for line, e in zip(lines, edges) if e == name],
                                        tag)
            gmsh.model.setPhysicalName(1, tag, name)
        for key, value in {"Mesh.Algorithm": 6, "Mesh.RandomSeed": 1, "General.NumThreads": 1,
                           "Mesh.SaveAll": 0, "Mesh.ElementOrder": 1}.items():
            gmsh.option.setNumber(key, value)

    return _write_model(path, build)


def _write_model(path: Path, build) -> Path:
    """gmsh session around `build()` (which adds and makes current one model): mesh that
    model in 2-D, write it as ASCII .msh 4.1, remove it, and leave a caller's session (its
    current model, its terminal setting) as it was."""
    gmsh = _gmsh()
    path.parent.mkdir(parents=True, exist_ok=True)
    owns = not _gmsh_initialized()
    if owns:
        gmsh.initialize(readConfigFiles=False)
    try:
        terminal = gmsh.option.getNumber("General.Terminal")
        caller_model = gmsh.model.getCurrent()
        build()
        try:
            gmsh.model.mesh.generate(2)
            gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
            gmsh.option.setNumber("Mesh.Binary", 0)
            gmsh.write(str(path))
        finally:
            gmsh.model.remove()
            if not owns:
                if caller_model in gmsh.model.list():
                    gmsh.model.setCurrent(caller_model)
                gmsh.option.setNumber("General.Terminal", terminal)
    finally:
        if owns:
            gmsh.finalize()
    return path


def check_msh(path) -> str:
    """'' if gmsh reads `path` whole and it holds triangles, else the reason (one line).
    A user's mesh is read once here, before any output exists, so that a truncated or
    garbled file is a one-line input error rather than a failure inside the run."""
    gmsh = _gmsh()
    owns = not _gmsh_initialized()
    if owns:
        gmsh.initialize(readConfigFiles=False)
    try:
        terminal = gmsh.option.getNumber("General.Terminal")
        gmsh.option.setNumber("General.Terminal", 0)
        before = set(gmsh.model.list())
        try:
            gmsh.open(str(path))
            types = gmsh.model.mesh.getElementTypes(dim=2)
            if len(types) == 0:
                return "it holds no 2-D cells"
            return ""
        except Exception as error:  # gmsh raises plain Exceptions with its last error
            return " ".join(str(error).split()) or "gmsh cannot read it"
        finally:
            for name in set(gmsh.model.list()) - before:
                gmsh.model.setCurrent(name)
                gmsh.model.remove()
            gmsh.option.setNumber("General.Terminal", terminal)
    finally:
        if owns:
            gmsh.finalize()


def physical_names(path) -> dict[str, tuple[int, int]]:
    """Physical names of an ASCII .msh file -> (dim, tag), from `$PhysicalNames`.

    Pure text parsing: cheap, needs neither gmsh nor dolfinx.  A file without the
    section gives an empty dict.
    """
    names: dict[str, tuple[int, int]] = {}
    with open(path, "r", encoding="utf-8", errors="replace") as handle:
        for line in handle:
            if line.strip() == "$PhysicalNames":
                break
        else:
            return names
        count = int(next(handle).strip())
        for _ in range(count):
            dim, tag, name = next(handle).strip().split(maxsplit=2)
            names[name.strip().strip('"')] = (int(dim), int(tag))
        if next(handle).strip() != "$EndPhysicalNames":
            raise ValueError(f"{path}: malformed $PhysicalNames section")
    return names


README_TEXT = """# Meshes

`bin_hopper_full.msh` and `bin_hopper_half.msh` are the default plane bin-hopper
meshes (`hopper_fenicsx.mesh.geometry.DEFAULT_MESHES`: full model and right half with a
symmetry line), ASCII gmsh format 4.1. Regenerate them with
`/usr/bin/python3 -m hopper_fenicsx.mesh.geometry --out meshes`.
"""


def write_default_meshes(out="meshes", verbose: bool = False) -> list[Path]:
    """Write every mesh of DEFAULT_MESHES into `out` (plus a README.md)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_msh(geom, out / f"{name}.msh", verbose=verbose)
             for name, geom in DEFAULT_MESHES.items()]
    (out / "README.md").write_text(README_TEXT, encoding="utf-8")
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python3 -m hopper_fenicsx.mesh.geometry",
        description="Regenerate the default bin-hopper meshes.",
    )
    parser.add_argument("--out", default="meshes", help="output directory (default: meshes)")
    parser.add_argument("--verbose", action="store_true", help="show gmsh output")
    args = parser.parse_args(argv)
    for path in write_default_meshes(args.out, verbose=args.verbose):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The parametrised plane bin-hopper, meshed with gmsh.

Coordinates: x horizontal, y vertical (up).  The outlet lies on y = 0, centred
on x = 0; the converging hopper walls rise to the bin-hopper transition at
y = hopper_height, above which the vertical bin walls hold a fill of height
`fill_height`, up to the free top at y = top_y.

The full model spans x in [-B/2, B/2].  The half model is the right half,
x in [0, B/2], with a `symmetry` line on x = 0.  The axisymmetric model meshes the same
half: it is the meridian section of a round silo (a cylinder on a cone), x the radius and
the `symmetry` line its axis.

Physical groups (fixed tags)::

    dim 2: granular = 1
    dim 1: bin_wall = 1, hopper_wall = 2, outlet = 3, top = 4, symmetry = 5

Regenerate the default meshes with::

    /usr/bin/python3 -m hopper_fenicsx.geometry --out meshes
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from .errors import SceneError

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
MODELS = ("full", "half", "axisymmetric")


MAX_CELLS = 2e6  # a mesh beyond this does not fit the machines the project targets
# The lengths a bin-hopper may have (m): a laboratory model to a large silo, with orders of
# magnitude to spare. Outside them the mesh would be degenerate (gmsh's tolerances are
# absolute) and the derived constants (areas, penalty * E / h) could leave the float range.
LENGTH_RANGE = (1e-3, 1e4)


def estimated_cells(area: float, size: float) -> float:
    """Triangles of a Frontal-Delaunay mesh of cell size `size` over `area` (about 2.3 per
    size^2: for the default bin-hopper at 0.05 m, 2226 estimated, 2262 made). Divided one
    size at a time: size ** 2 underflows to 0 below about 1e-154 (and overflows to inf)."""
    if not size > 0:
        return math.inf
    return 2.3 * (area / size) / size


@dataclass(frozen=True)
class BinHopper:
    """A plane bin-hopper: vertical-walled bin above a symmetric wedge hopper.

    All lengths in metres, the angle in degrees.

    bin_width:          width B of the bin.
    fill_height:        height of the fill in the vertical-walled bin section,
                        measured from the bin-hopper transition.
    half_angle:         hopper half-angle from the vertical.
    outlet_width:       width of the outlet slot (full width, also for the
                        half model).
    mesh_size:          target element size away from the outlet/transition.
    outlet_refinement:  element size at the outlet and at the bin-hopper
                        transition is mesh_size * outlet_refinement (1.0 means
                        a uniform mesh).
    model:              "full", "half" (right half with a symmetry line) or
                        "axisymmetric" (the half as the meridian section of a round
                        silo, the symmetry line its axis).
    """

    bin_width: float = 1.0
    fill_height: float = 2.0
    half_angle: float = 30.0
    outlet_width: float = 0.2
    mesh_size: float = 0.05
    outlet_refinement: float = 1.0
    model: str = "full"

    def __post_init__(self):
        def positive(name):
            value = getattr(self, name)
            if not _is_real(value) or not value > 0:
                raise SceneError(f"geometry.{name}", f"must be a positive number, got {value!r}")
            low, high = LENGTH_RANGE
            if name != "mesh_size" and not low <= value <= high:
                raise SceneError(f"geometry.{name}", f"must lie in [{low:g}, {high:g}] m, "
                                 f"got {value!r}")

        positive("bin_width")
        positive("fill_height")
        if not _is_real(self.half_angle) or not 0.0 < self.half_angle < 90.0:
            raise SceneError(
                "geometry.half_angle",
                f"must lie strictly between 0 and 90 degrees, got {self.half_angle!r}",
            )
        positive("outlet_width")
        if self.outlet_width >= self.bin_width:
            raise SceneError(
                "geometry.outlet_width",
                f"outlet width {self.outlet_width!r} must be smaller than the bin width "
                f"{self.bin_width!r}",
            )
        low, high = LENGTH_RANGE
        if not low <= self.hopper_height <= high:  # a near-flat or a needle hopper
            raise SceneError("geometry.half_angle", f"{self.half_angle!r} degrees makes the "
                             f"hopper {self.hopper_height:.3g} m high (bin_width "
                             f"{self.bin_width!r}, outlet_width {self.outlet_width!r}); "
                             f"lengths lie in [{low:g}, {high:g}] m")
        positive("mesh_size")
        limit = min(self.bin_width, self.fill_height) / 2.0
        if self.mesh_size > limit:
            raise SceneError(
                "geometry.mesh_size",
                f"mesh size {self.mesh_size!r} is larger than min(bin_width, fill_height)/2 "
                f"= {limit!r}",
            )
        if not _is_real(self.outlet_refinement) or not 0.0 < self.outlet_refinement <= 1.0:
            raise SceneError(
                "geometry.outlet_refinement",
                f"must lie in (0, 1], got {self.outlet_refinement!r}",
            )
        if self.model not in MODELS:
            raise SceneError(
                "geometry.model", f"must be one of {', '.join(MODELS)}, got {self.model!r}"
            )
        cells = estimated_cells(self.area, self.mesh_size)
        if cells > MAX_CELLS:  # refused before gmsh is asked (it would prompt, or run for hours)
            raise SceneError("geometry.mesh_size", f"{self.mesh_size!r} m would make about "
                             f"{cells:.2g} cells (limit {MAX_CELLS:.0e})")
        cells += self.refined_cells
        if cells > MAX_CELLS:
            raise SceneError("geometry.outlet_refinement", f"{self.outlet_refinement!r} at "
                             f"mesh_size {self.mesh_size!r} m would make about {cells:.2g} "
                             f"cells (limit {MAX_CELLS:.0e})")

    @property
    def refined_cells(self) -> float:
        """An upper estimate of the cells outlet_refinement adds: the size grows linearly
        from mesh_size * r at the outlet and the transition to mesh_size half a bin width
        away, so a strip of that width along them holds about 1 / r times the cells of the
        uniform mesh's strip (0 for r = 1)."""
        r, h = self.outlet_refinement, self.mesh_size
        lines = self.outlet_width + self.bin_width
        return estimated_cells(lines * 0.5 * self.bin_width, h) * (1.0 - r) / r

    @property
    def sectioned(self) -> bool:
        """Whether the mesh is the right half, cut on x = 0 (the half and the axisymmetric
        model): the mesh of both is the same."""
        return self.model != "full"

    @property
    def axisymmetric(self) -> bool:
        return self.model == "axisymmetric"

    @property
    def hydraulic_radius(self) -> float:
        """The bin's cross-section over its wall's perimeter (Janssen's and EN 1991-4's A/U):
        B/2 for the plane bin (two walls per metre of depth), D/4 for the round one,
        whose diameter D is the bin width."""
        return self.bin_width / (4.0 if self.axisymmetric else 2.0)

    @property
    def hopper_shape_factor(self) -> float:
        """EN 1991-4's S of the hopper's slice balance: 1 for a wedge, 2 for a cone."""
        return 2.0 if self.axisymmetric else 1.0

    @property
    def hopper_height(self) -> float:
        """Height of the converging hopper section, outlet to transition."""
        half_gap = 0.5 * (self.bin_width - self.outlet_width)
        slope = math.tan(math.radians(self.half_angle))  # 0 for a subnormal angle
        return half_gap / slope if slope > 0 else math.inf

    @property
    def transition_y(self) -> float:
        """y of the bin-hopper transition."""
        return self.hopper_height

    @property
    def top_y(self) -> float:
        """y of the free top of the fill."""
        return self.hopper_height + self.fill_height

    @property
    def x_min(self) -> float:
        return 0.0 if self.sectioned else -0.5 * self.bin_width

    @property
    def x_max(self) -> float:
        return 0.5 * self.bin_width

    @property
    def area(self) -> float:
        """Area of the meshed fill region (half of the full area for the half model)."""
        full = (
            0.5 * (self.bin_width + self.outlet_width) * self.hopper_height
            + self.bin_width * self.fill_height
        )
        return 0.5 * full if self.sectioned else full

    def half_width_at(self, y: float) -> float:
        """Half-width of the fill region at height y (0 <= y <= top_y)."""
        if y >= self.hopper_height:
            return 0.5 * self.bin_width
        return 0.5 * self.outlet_width + y * math.tan(math.radians(self.half_angle))


def _is_real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


DEFAULT_MESHES = {
    "bin_hopper_full": BinHopper(),
    "bin_hopper_half": BinHopper(model="half"),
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
    h = geom.mesh_size

    def point(x, y):
        return geo.addPoint(x, y, 0.0, h)

    def line(a, b):
        return geo.addLine(a, b)

    groups = {key: [] for key in BOUNDARY_TAGS}
    transition_points = []
    if geom.model == "full":
        p_ol, p_or = point(-w / 2, 0.0), point(w / 2, 0.0)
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
meshes (`hopper_fenicsx.geometry.DEFAULT_MESHES`: full model and right half with a
symmetry line), ASCII gmsh format 4.1. Regenerate them with
`/usr/bin/python3 -m hopper_fenicsx.geometry --out meshes`.
"""


def write_default_meshes(out="meshes", verbose: bool = False) -> list[Path]:
    """Write every mesh of DEFAULT_MESHES into `out` (plus a README.md)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_msh(geom, out / f"{name}.msh", verbose=verbose) for name, geom in DEFAULT_MESHES.items()]
    (out / "README.md").write_text(README_TEXT, encoding="utf-8")
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python3 -m hopper_fenicsx.geometry",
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

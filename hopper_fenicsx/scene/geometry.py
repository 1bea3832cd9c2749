"""The bin-hopper's parameters: the scene's [geometry] table, its validation and the
quantities derived from it (wall positions, estimated cell counts).

Coordinates: x horizontal, y vertical (up).  The outlet lies on y = 0, centred on
x = outlet_offset (0 unless an eccentric full model); the converging hopper walls rise to
the bin-hopper transition at y = hopper_height, above which the vertical bin walls hold a
fill of height `fill_height`, up to the free top at y = top_y.  The full model spans
x in [-B/2, B/2]; the half model is the right half with a `symmetry` line on x = 0; the
axisymmetric model meshes the same half as the meridian section of a round silo, x the
radius.  Meshing them is `hopper_fenicsx.mesh.geometry`'s job.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hopper_fenicsx.errors import SceneError

MODELS = ("full", "half", "axisymmetric")

#: What a boundary is to the silo, whatever it is called: the bin's vertical wall, the
#: hopper's converging wall, the outlet, the fill's top, the symmetry line (or axis) of a
#: sectioned model. The design report, Figs. 3-4, the discharge rate and the flow pattern
#: ask the scene which boundary has a role (`Scene.boundary_with_role`), never for a name.
ROLES = ("bin_wall", "hopper_wall", "outlet", "top", "symmetry")
BIN_WALL, HOPPER_WALL, OUTLET, TOP, SYMMETRY = ROLES
#: A `role` that gives a boundary named after a role none (`role = "none"`).
NO_ROLE = "none"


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
    outlet_offset:      the outlet's centre's x in the full model (0: concentric); the
                        hopper's two walls then take the angles `wall_angles`.
    """
    # What each key means and which values it takes (docs/scenes.md, scene/reference.py):
    # key -> (allowed values, meaning).
    FIELD_DOC = {
        "bin_width": ("> 0", "width B of the bin (the diameter of a round one), m"),
        "fill_height": ("> 0", "height of the fill in the bin above the bin-hopper "
                        "transition, m"),
        "half_angle": ("(0, 90)", "hopper half-angle from the vertical, degrees"),
        "outlet_width": ("> 0, below bin_width", "width of the outlet (the full width, also "
                         "for the half model), m"),
        "mesh_size": ("> 0, at most min(bin_width, fill_height) / 2 and about 2e6 cells",
                      "target element size away from the outlet and the transition, m"),
        "outlet_refinement": ("(0, 1] (1: a uniform mesh)", "element size at the outlet and "
                              "the transition, as a fraction of mesh_size"),
        "model": ('"full" | "half" | "axisymmetric" | "3d"', "the whole plane section, its "
                  "right half with a symmetry line, that half as a round silo's meridian "
                  "section, or a three-dimensional silo (its keys below)"),
        "outlet_offset": (">= 0, up to (bin_width - outlet_width) / 2; the full model only",
                          "x of the outlet's centre (an eccentric outlet: the hopper's right "
                          "wall steepens, its left one flattens), m"),
    }

    bin_width: float = 1.0
    fill_height: float = 2.0
    half_angle: float = 30.0
    outlet_width: float = 0.2
    mesh_size: float = 0.05
    outlet_refinement: float = 1.0
    model: str = "full"
    outlet_offset: float = 0.0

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
        e = self.outlet_offset
        if not _is_real(e) or not 0.0 <= e <= self.max_offset * (1 + 1e-12):
            raise SceneError("geometry.outlet_offset", f"must lie in [0, {self.max_offset:.6g}]"
                             f" m (the outlet inside the bin), got {e!r}")
        if e > 0 and self.model != "full":
            raise SceneError("geometry.outlet_offset", f"an offset outlet needs the full "
                             f"model (a {self.model} section is symmetric), got {e!r}")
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
    def boundary_roles(self) -> dict:
        """Boundary name -> role of the bin-hopper's mesh: each boundary has the role of
        its name (the symmetry line only in a sectioned model)."""
        return {name: name for name in ROLES if name != "symmetry" or self.sectioned}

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
    def max_offset(self) -> float:
        """The largest outlet_offset: the outlet's right end under the right bin wall."""
        return 0.5 * (self.bin_width - self.outlet_width)

    @property
    def wall_angles(self) -> tuple[float, float]:
        """The left and the right hopper wall's angle from the vertical (degrees): the
        half-angle both for a concentric outlet; an offset one flattens the left wall and
        steepens the right one (vertical at the largest offset)."""
        run, H = self.max_offset, self.hopper_height
        return tuple(math.degrees(math.atan2(run + s * self.outlet_offset, H)) for s in (1, -1))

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
        """Half-width of the fill region at height y (0 <= y <= top_y); an offset outlet
        shifts the hopper's section, not its width."""
        if y >= self.hopper_height:
            return 0.5 * self.bin_width
        return 0.5 * self.outlet_width + y * math.tan(math.radians(self.half_angle))


def _is_real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


DEFAULT_MESHES = {
    "bin_hopper_full": BinHopper(),
    "bin_hopper_half": BinHopper(model="half"),
}


def polygon_bin_hopper(vertices, roles, axisymmetric: bool = False,
                       size: float = 0.0) -> BinHopper | None:
    """The bin-hopper a polygon draws, read off its role-tagged edges, or None if it draws
    none. `roles[i]` is the role of edge i (vertex i to i + 1; None: no role).

    The rule: the polygon is a bin-hopper drawn as the built-in one is. Its `outlet` edges
    lie on y = 0, centred on x = 0; its `bin_wall` edges are vertical at x = +-B/2 (only
    x = B/2 in a section, whose polygon starts at x = 0); its `hopper_wall` edges lie on
    the straight lines from the outlet's ends to the bin walls' lower ends; and the polygon
    encloses the bin-hopper's area (nothing else bulges out). The dimensions follow: B,
    the outlet width, the transition at the bin walls' lowest point, the fill height up to
    their highest, the half-angle from the hopper's slope. Anything else: None (no design
    report, no Janssen or EN 1991-4 references)."""
    points = [(float(x), float(y)) for x, y in vertices]
    n = len(points)
    if len(roles) != n:
        return None
    span = max(max(p[i] for p in points) - min(p[i] for p in points) for i in (0, 1))
    tol = 1e-6 * span

    def corners(role):
        return [p for i in range(n) if roles[i] == role for p in (points[i], points[(i + 1) % n])]

    bins, hoppers, outlets = corners(BIN_WALL), corners(HOPPER_WALL), corners(OUTLET)
    if not (bins and hoppers and outlets):
        return None
    x_min = min(x for x, _ in points)
    sectioned = x_min > -tol
    if sectioned and abs(x_min) > tol:
        return None  # a section starts at x = 0 (its symmetry line or axis)
    half_b = max(abs(x) for x, _ in bins)
    half_w = max(abs(x) for x, _ in outlets)
    H = min(y for _, y in bins)
    top = max(y for _, y in bins)
    if (any(abs(abs(x) - half_b) > tol for x, _ in bins)
            or any(abs(y) > tol for _, y in outlets) or not 0 < half_w < half_b - tol
            or not H > tol or not top > H + tol or max(y for _, y in points) > top + tol):
        return None
    if not sectioned:  # both sides, mirrored
        if not (min(x for x, _ in bins) < 0 < max(x for x, _ in bins)
                and abs(min(x for x, _ in outlets) + half_w) <= tol):
            return None
    slope = (half_b - half_w) / H
    if any(abs(abs(x) - (half_w + y * slope)) > tol or not -tol <= y <= H + tol
           for x, y in hoppers):
        return None
    model = "axisymmetric" if axisymmetric else ("half" if sectioned else "full")

    def clean(value):  # 12 digits: a half-angle of 30, not 29.999999999999996
        return float(f"{value:.12g}")

    fill = clean(top - H)
    try:
        geometry = BinHopper(bin_width=clean(2 * half_b), fill_height=fill,
                             half_angle=clean(math.degrees(math.atan(slope))),
                             outlet_width=clean(2 * half_w),
                             mesh_size=min(size or math.inf, min(2 * half_b, fill) / 2),
                             model=model)
    except SceneError:
        return None
    x, y = [p[0] for p in points], [p[1] for p in points]
    area = 0.5 * abs(sum(x[i] * y[(i + 1) % n] - x[(i + 1) % n] * y[i] for i in range(n)))
    if abs(area - geometry.area) > 1e-6 * geometry.area:
        return None
    return geometry

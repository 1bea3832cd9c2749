"""A three-dimensional silo's parameters (`Silo3D`): validation and the closed forms of
its volume, its boundary roles' areas and its bin's hydraulic radius.

Coordinates: z vertical (up), the bin's axis the z axis. The outlet lies on z = 0, its
centre at (outlet_offset, 0, 0); the hopper rises to the bin-hopper transition at
z = hopper_height, above which the vertical bin walls hold the fill up to the free top at
z = top_z. A round silo is a cylinder of diameter bin_width on a cone; a rectangular one a
box of bin_width (along x) by bin_depth (along y) on a pyramid, or on a wedge when the
outlet spans the whole depth. The hopper joins the bin's bottom rim to the outlet's rim by
straight lines (a ruled surface), so an offset outlet makes an oblique cone or pyramid.
A flat-bottomed silo (hopper = "flat") has no hopper: the bin stands on a floor at z = 0
with an orifice in it. Meshing is `hopper_fenicsx.mesh.geometry_3d`'s job; a scene's
[geometry] with model = "3d" is one (scene.spec), whose run its curved or edged walls stop
for now (model.walls, docs/three-d-geometry.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.scene.geometry import LENGTH_RANGE, MAX_CELLS, _is_real

SHAPES = ("round", "rectangular")
HOPPERS = ("converging", "flat")

#: Boundary roles of a 3-D silo: the 2-D roles without `symmetry` (only whole silos are
#: meshed) and with `floor`, the flat bottom around an orifice. The floor is a role of its
#: own, not a `hopper_wall`: what asks for the hopper wall (its friction, EN 1991-4's
#: hopper loads, the mass/funnel flow criterion by hopper angle) must not get a flat floor.
ROLES_3D = ("bin_wall", "hopper_wall", "outlet", "top", "floor")

# Tetrahedra per mesh_size^3 of volume that gmsh's Delaunay mesher makes at a uniform size:
# measured 4.7 (h = 0.05) to 5.2 (h = 0.1, where the boundary's smaller cells count more)
# for the round, rectangular and flat silos of 1 m (gmsh 4.8;
# tests/test_geometry_3d.py::test_cell_estimate_brackets_gmsh).
TETS_PER_SIZE3 = 5.5


def estimated_tets(volume: float, size: float) -> float:
    """Tetrahedra of a uniform mesh of cell size `size` over `volume` (an upper estimate),
    divided one size at a time so that tiny sizes do not underflow to 0."""
    if not size > 0:
        return math.inf
    return TETS_PER_SIZE3 * (volume / size) / size / size


@dataclass(frozen=True)
class Silo3D:
    """A three-dimensional silo: a vertical bin above a converging hopper, or on a floor.

    All lengths in metres, the angle in degrees (FIELD_DOC says what each field takes).
    """
    FIELD_DOC = {
        "shape": ('"round" | "rectangular"', "a cylinder on a cone, or a box on a pyramid "
                  "(or a wedge)"),
        "hopper": ('"converging" | "flat"', "a hopper below the bin, or a flat floor with "
                   "an orifice"),
        "bin_width": ("> 0", "the bin's diameter (round) or its side along x (rectangular), m"),
        "bin_depth": ("0 (round); >= 0 (rectangular, 0: bin_width)", "the rectangular bin's "
                      "side along y, m"),
        "fill_height": ("> 0", "height of the fill in the bin above the transition (above "
                        "the floor when flat), m"),
        "half_angle": ("(0, 90)", "the hopper's half-angle from the vertical, measured in "
                       "the x-z plane of the concentric hopper; it fixes the hopper's height "
                       "(ignored when flat), degrees"),
        "outlet_width": ("> 0, below bin_width", "the outlet's diameter (round) or its side "
                         "along x (rectangular), m"),
        "outlet_depth": ("0 (round); (0, bin_depth] or 0 (rectangular)", "the rectangular "
                         "outlet's side along y; bin_depth makes a wedge hopper; 0: "
                         "bin_depth - (bin_width - outlet_width), all four walls at the "
                         "half-angle, m"),
        "outlet_offset": (">= 0, up to where the outlet meets the hopper's edge",
                          "distance of the outlet's centre from the axis, along x, m"),
        "mesh_size": ("> 0, at most half the bin's smallest side and fill_height, and about "
                      "2e6 cells", "target element size away from the outlet and the "
                      "transition, m"),
        "outlet_refinement": ("(0, 1] (1: a uniform mesh)", "element size at the outlet's "
                              "and the transition's rims, as a fraction of mesh_size"),
    }

    shape: str = "round"
    hopper: str = "converging"
    bin_width: float = 1.0
    bin_depth: float = 0.0
    fill_height: float = 1.0
    half_angle: float = 30.0
    outlet_width: float = 0.2
    outlet_depth: float = 0.0
    outlet_offset: float = 0.0
    mesh_size: float = 0.1
    outlet_refinement: float = 1.0

    @classmethod
    def from_table(cls, table: dict, where: str = "geometry") -> "Silo3D":
        """The silo of a scene's [geometry] table: unknown keys and wrong types are
        SceneErrors naming the key, as for every other table."""
        from hopper_fenicsx.scene.spec import _build  # spec imports the 2-D geometry
        return _build(cls, table, where)

    def __post_init__(self):
        _check_choices(self)
        _check_lengths(self)
        _positive(self, "mesh_size")
        r = self.outlet_refinement
        if not _is_real(r) or not 0.0 < r <= 1.0:
            raise SceneError("geometry.outlet_refinement", f"must lie in (0, 1], got {r!r}")
        _check_outlet(self)  # after the sizes: a flat round floor's offset limit uses them
        _check_sizes(self)

    # --- what a scene asks of its geometry (as of scene.geometry.BinHopper) -------------
    model = "3d"  # a class constant, not a field: the [geometry] table's key that chose it
    axisymmetric = False
    sectioned = False  # a whole silo: no symmetry plane

    @property
    def boundary_roles(self) -> dict:
        """Boundary name -> role of its mesh: each boundary has the role of its name."""
        return {role: role for role in self.roles}

    # --- the resolved dimensions -----------------------------------------------------
    @property
    def is_round(self) -> bool:
        return self.shape == "round"

    @property
    def flat(self) -> bool:
        return self.hopper == "flat"

    @property
    def depth(self) -> float:
        """The bin's side along y (the diameter for a round bin)."""
        return self.bin_width if self.is_round or not self.bin_depth else self.bin_depth

    @property
    def outlet_y(self) -> float:
        """The outlet's side along y (its diameter for a round outlet)."""
        if self.is_round:
            return self.outlet_width
        return self.outlet_depth or self.depth - (self.bin_width - self.outlet_width)

    @property
    def wedge(self) -> bool:
        """A rectangular hopper converging along x only (its end walls vertical)."""
        return not self.is_round and not self.flat and self.outlet_y == self.depth

    @property
    def max_offset(self) -> float:
        """The largest outlet_offset: the outlet's edge on the hopper's (the bin's) edge.
        A round orifice in a flat floor keeps one outlet cell of floor to the wall: a
        circle tangent to the wall would leave a cusp no mesh can fill."""
        gap = 0.5 * (self.bin_width - self.outlet_width)
        if self.flat and self.is_round:
            return gap - self.mesh_size * self.outlet_refinement
        return gap

    @property
    def hopper_height(self) -> float:
        """Height of the hopper, outlet to transition (0 for a flat bottom)."""
        if self.flat:
            return 0.0
        slope = math.tan(math.radians(self.half_angle))
        return 0.5 * (self.bin_width - self.outlet_width) / slope if slope > 0 else math.inf

    @property
    def transition_z(self) -> float:
        return self.hopper_height

    @property
    def top_z(self) -> float:
        return self.hopper_height + self.fill_height

    @property
    def wall_angles(self) -> tuple[float, float]:
        """The steepest and the shallowest hopper wall's angle from the vertical in the
        x-z plane (degrees): the half-angle each for a concentric outlet; an offset one
        steepens the +x side and flattens the -x side."""
        if self.flat:
            return (90.0, 90.0)
        run = 0.5 * (self.bin_width - self.outlet_width)
        H = self.hopper_height
        return tuple(math.degrees(math.atan2(run + s * self.outlet_offset, H)) for s in (-1, 1))

    @property
    def roles(self) -> tuple[str, ...]:
        """The boundary roles this silo's mesh has."""
        return tuple(r for r in ROLES_3D if r != ("hopper_wall" if self.flat else "floor"))

    # --- closed forms ------------------------------------------------------------------
    def _section_area(self, width: float, depth: float) -> float:
        return math.pi * width * depth / 4.0 if self.is_round else width * depth

    @property
    def volume(self) -> float:
        """The fill's volume. A horizontal section of the hopper is the outlet's shape
        scaled and shifted linearly with z, so its area is a quadratic in z whatever the
        offset (Cavalieri) and Simpson's rule on it is exact."""
        bin_volume = self._section_area(self.bin_width, self.depth) * self.fill_height
        if self.flat:
            return bin_volume
        bottom = self._section_area(self.outlet_width, self.outlet_y)
        top = self._section_area(self.bin_width, self.depth)
        middle = self._section_area(0.5 * (self.bin_width + self.outlet_width),
                                    0.5 * (self.depth + self.outlet_y))
        return bin_volume + self.hopper_height * (bottom + 4.0 * middle + top) / 6.0

    def role_areas(self) -> dict[str, float]:
        """Role -> area of its surface."""
        a, b = self.bin_width, self.depth
        perimeter = math.pi * a if self.is_round else 2.0 * (a + b)
        top = self._section_area(a, b)
        outlet = self._section_area(self.outlet_width, self.outlet_y)
        areas = {"bin_wall": perimeter * self.fill_height, "outlet": outlet, "top": top}
        if self.flat:
            areas["floor"] = top - outlet
        else:
            areas["hopper_wall"] = self._hopper_wall_area()
        return {role: areas[role] for role in self.roles}

    def _hopper_wall_area(self) -> float:
        H, e = self.hopper_height, self.outlet_offset
        run_x = 0.5 * (self.bin_width - self.outlet_width)
        if self.is_round:
            # The ruled surface between the rims: at angle t its generator's horizontal run
            # is run_x - e cos t, and dA = rho(z) sqrt(H^2 + run^2) dt dz' over the slant, so
            # A = (R + r)/2 * integral of sqrt(H^2 + (run_x - e cos t)^2) over t. For e > 0
            # that is an elliptic integral; the trapezoidal rule on a smooth periodic
            # integrand converges geometrically (256 points: round-off).
            t = np.arange(256) * (2.0 * math.pi / 256)
            mean = float(np.mean(np.hypot(H, run_x - e * np.cos(t))))
            return 0.25 * (self.bin_width + self.outlet_width) * 2.0 * math.pi * mean
        run_y = 0.5 * (self.depth - self.outlet_y)
        x_walls = 0.5 * (self.depth + self.outlet_y) * (math.hypot(H, run_x - e)
                                                        + math.hypot(H, run_x + e))
        y_walls = (self.bin_width + self.outlet_width) * math.hypot(H, run_y)
        return x_walls + y_walls

    @property
    def hydraulic_radius(self) -> float:
        """The bin's cross-section over its perimeter, A/U: D/4 round, ab/(2(a+b))."""
        if self.is_round:
            return self.bin_width / 4.0
        return self.bin_width * self.depth / (2.0 * (self.bin_width + self.depth))

    # --- cell estimates ------------------------------------------------------------------
    @property
    def rim_length(self) -> float:
        """Length of the refined rims: the outlet's and the transition's (the floor's
        edge when flat)."""
        def rim(width, depth):
            return math.pi * width if self.is_round else 2.0 * (width + depth)
        return rim(self.outlet_width, self.outlet_y) + rim(self.bin_width, self.depth)

    @property
    def refined_cells(self) -> float:
        """An upper estimate of the tetrahedra outlet_refinement adds. The size grows
        linearly from h r at a rim to h at L = bin_width / 2 from it; over a half-tube of
        radius L around a rim of length l the cells number c pi l (integral of d / s(d)^3)
        = c pi l L^2 / (2 r h^3), of which c pi l L^2 / (2 h^3) are the uniform mesh's."""
        r, h = self.outlet_refinement, self.mesh_size
        L = 0.5 * self.bin_width
        tube = 0.5 * math.pi * self.rim_length * L * L
        return estimated_tets(tube, h) * (1.0 - r) / r

    @property
    def estimated_cells(self) -> float:
        return estimated_tets(self.volume, self.mesh_size) + self.refined_cells


def _check_choices(silo: Silo3D) -> None:
    for name, allowed in (("shape", SHAPES), ("hopper", HOPPERS)):
        value = getattr(silo, name)
        if value not in allowed:
            raise SceneError(f"geometry.{name}", f"must be one of {', '.join(allowed)}, "
                             f"got {value!r}")


def _positive(silo: Silo3D, name: str, zero_allowed: bool = False) -> None:
    value = getattr(silo, name)
    if not _is_real(value) or not (value > 0 or zero_allowed and value == 0):
        kind = "a number >= 0" if zero_allowed else "a positive number"
        raise SceneError(f"geometry.{name}", f"must be {kind}, got {value!r}")
    low, high = LENGTH_RANGE
    if name != "mesh_size" and value and not low <= value <= high:
        raise SceneError(f"geometry.{name}", f"must lie in [{low:g}, {high:g}] m, got {value!r}")


def _check_lengths(silo: Silo3D) -> None:
    _positive(silo, "bin_width")
    _positive(silo, "bin_depth", zero_allowed=True)
    _positive(silo, "fill_height")
    if silo.is_round and silo.bin_depth:
        raise SceneError("geometry.bin_depth", f"a round bin has no depth (its diameter is "
                         f"bin_width), got {silo.bin_depth!r}")
    if silo.flat:
        return
    if not _is_real(silo.half_angle) or not 0.0 < silo.half_angle < 90.0:
        raise SceneError("geometry.half_angle", f"must lie strictly between 0 and 90 "
                         f"degrees (a flat floor is hopper = \"flat\"), got {silo.half_angle!r}")


def _check_outlet(silo: Silo3D) -> None:
    _positive(silo, "outlet_width")
    if silo.outlet_width >= silo.bin_width:
        raise SceneError("geometry.outlet_width", f"outlet width {silo.outlet_width!r} must "
                         f"be smaller than the bin width {silo.bin_width!r}")
    _positive(silo, "outlet_depth", zero_allowed=True)
    if silo.is_round and silo.outlet_depth:
        raise SceneError("geometry.outlet_depth", f"a round outlet has no depth (its "
                         f"diameter is outlet_width), got {silo.outlet_depth!r}")
    if not silo.is_round and not 0 < silo.outlet_y <= silo.depth:
        what = "outlet_depth" if silo.outlet_depth else "outlet_depth (0: equal angles)"
        raise SceneError("geometry.outlet_depth", f"{what} makes the outlet "
                         f"{silo.outlet_y:.6g} m deep; it must lie in (0, bin depth "
                         f"{silo.depth:.6g}]")
    low, high = LENGTH_RANGE
    if not silo.flat and not low <= silo.hopper_height <= high:
        raise SceneError("geometry.half_angle", f"{silo.half_angle!r} degrees makes the "
                         f"hopper {silo.hopper_height:.3g} m high; lengths lie in "
                         f"[{low:g}, {high:g}] m")
    if silo.max_offset < 0:  # a flat round floor narrower than one outlet cell
        raise SceneError("geometry.outlet_width", f"{silo.outlet_width!r} leaves less than "
                         f"one outlet cell ({silo.mesh_size * silo.outlet_refinement:.3g} m) "
                         f"of floor beside the orifice")
    e = silo.outlet_offset
    if not _is_real(e) or not 0.0 <= e <= silo.max_offset * (1 + 1e-12):
        raise SceneError("geometry.outlet_offset", f"must lie in [0, {silo.max_offset:.6g}] "
                         f"m (the outlet inside the bin), got {e!r}")


def _check_sizes(silo: Silo3D) -> None:
    limit = min(silo.bin_width, silo.depth, silo.fill_height) / 2.0
    if silo.mesh_size > limit:
        raise SceneError("geometry.mesh_size", f"mesh size {silo.mesh_size!r} is larger "
                         f"than half the bin's smallest side and fill height, {limit!r}")
    r = silo.outlet_refinement
    cells = estimated_tets(silo.volume, silo.mesh_size)
    if cells > MAX_CELLS:  # refused before gmsh is asked (it would run for hours)
        raise SceneError("geometry.mesh_size", f"{silo.mesh_size!r} m would make about "
                         f"{cells:.2g} cells (limit {MAX_CELLS:.0e})")
    if silo.estimated_cells > MAX_CELLS:
        raise SceneError("geometry.outlet_refinement", f"{r!r} at mesh_size "
                         f"{silo.mesh_size!r} m would make about {silo.estimated_cells:.2g} "
                         f"cells (limit {MAX_CELLS:.0e})")

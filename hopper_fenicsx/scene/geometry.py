"""The bin-hopper's parameters: the scene's [geometry] table, its validation and the
quantities derived from it (wall positions, estimated cell counts).

Coordinates: x horizontal, y vertical (up).  The outlet lies on y = 0, centred
on x = 0; the converging hopper walls rise to the bin-hopper transition at
y = hopper_height, above which the vertical bin walls hold a fill of height
`fill_height`, up to the free top at y = top_y.  The full model spans x in [-B/2, B/2]; the
half model is the right half with a `symmetry` line on x = 0; the axisymmetric model meshes
the same half as the meridian section of a round silo, x the radius.  Meshing them is
`hopper_fenicsx.mesh.geometry`'s job.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hopper_fenicsx.errors import SceneError

MODELS = ("full", "half", "axisymmetric")


MAX_CELLS = 2e6  # a mesh beyond this does not fit the machines the project targets


def estimated_cells(area: float, size: float) -> float:
    """Triangles of a Frontal-Delaunay mesh of cell size `size` over `area` (about 2.3 per
    size^2: for the default bin-hopper at 0.05 m, 2226 estimated, 2262 made)."""
    return 2.3 * area / size ** 2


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
        "model": ('"full" | "half" | "axisymmetric"', "the whole plane section, its right "
                  "half with a symmetry line, or that half as a round silo's meridian section"),
    }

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
        return half_gap / math.tan(math.radians(self.half_angle))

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

"""Silos in three dimensions, through the whole run with the default settings, against the
sections and closed forms: a round bin's frictionless wall carries none of the weight (on
its faceted surface each facet's own normal would lock the flow and carry most of it), the
round fill's meridian wall pressures are the axisymmetric run's, and a square bin's walls
carry Janssen's pressure with A/U = a/4 away from the corners."""
import tomllib

import numpy as np
import pytest

from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.outputs.io import read_csv
from hopper_fenicsx.scene.spec import scene_from_dict
from hopper_fenicsx.silo.references import janssen_pressure
from hopper_fenicsx.silo.wall_measures import depth_band_gaps

pytestmark = pytest.mark.parallel

SILO_3D = """name = "silo_3d"
[geometry]
model = "3d"
shape = "{shape}"
hopper = "{hopper}"
fill_height = {fill}
mesh_size = {size}
[material]
model = "elastic"
[output]
xdmf = false
figures = false
[boundaries.bin_wall]
{wall}
[boundaries.{bottom}]
{wall}
[boundaries.outlet]
kind = "rigid"
[boundaries.top]
kind = "traction"
"""
FRICTION = 'kind = "friction"\nmu_w = 0.4'


def _scene(**fields):
    return scene_from_dict(tomllib.loads(SILO_3D.format(**fields)))


def test_a_3d_silo_scene_reads_back_as_it_was_written():
    """geometry.model = "3d" is a Silo3D whose roles are its boundaries' names."""
    from hopper_fenicsx.scene.geometry_3d import Silo3D
    for shape, hopper, bottom in (("round", "converging", "hopper_wall"),
                                  ("rectangular", "flat", "floor")):
        scene = _scene(shape=shape, hopper=hopper, bottom=bottom, fill=1.0, size=0.2,
                       wall=FRICTION)
        assert isinstance(scene.geometry, Silo3D) and scene.geometry.shape == shape
        assert scene.roles() == {r: r for r in ("bin_wall", bottom, "outlet", "top")}
        again = scene_from_dict(tomllib.loads(scene.to_toml()))
        assert again.geometry == scene.geometry


def test_a_round_bins_frictionless_wall_carries_none_of_the_weight(shared_dir, comm):
    """Slip walls: the vertical cylinder's normal is horizontal, so the bin wall carries no
    weight and the cone and the closed outlet carry all of it. The wall is held along its
    nodes' normals (walls.SlipWall.curved); held along each facet's own, it carried 60%."""
    scene = _scene(shape="round", hopper="converging", bottom="hopper_wall", fill=1.0,
                   size=0.2, wall='kind = "slip"')
    result = run_scene(scene, shared_dir / "round-slip", comm, quiet=True)
    summary = result.summary
    assert summary["equilibrium_error"] < 1e-8
    carried = summary["reactions_vertical"]
    assert abs(carried["bin_wall"]) < 0.02 * summary["weight"]
    assert carried["hopper_wall"] + carried["outlet"] == pytest.approx(summary["weight"],
                                                                       rel=0.02)


@pytest.fixture(scope="module")
def round_fills(shared_dir, comm):
    """The fill scene (Mohr-Coulomb, walls mu_w = 0.4) as a round silo, axisymmetric and
    in 3-D, at the same mesh sizes (h = 0.15, half that at the outlet and the transition)."""
    rows = {}
    for model in ("axisymmetric", "3d"):
        scene = load_scene("fill", [f"geometry.model={model}", "geometry.mesh_size=0.15",
                                    "geometry.outlet_refinement=0.5",
                                    "output.xdmf=false", "output.figures=false"])
        result = run_scene(scene, shared_dir / f"round-fill-{model}", comm, quiet=True)
        assert result.summary["equilibrium_error"] < 1e-4
        rows[model] = read_csv(result.directory / "wall_pressure.csv")
    return rows


@pytest.mark.parametrize("wall, bands", [("bin_wall", 8), ("hopper_wall", 4)])
def test_the_round_fill_in_3d_carries_the_axisymmetric_wall_pressures(round_fills, wall,
                                                                       bands):
    """Around the wall, over each depth band (about the mesh size high), the 3-D facet
    means' mean is the axisymmetric run's to 3% of the wall's largest pressure."""
    end = max(r["time"] for r in round_fills["3d"])
    section = [r for r in round_fills["axisymmetric"]
               if r["wall"] == wall and abs(r["time"] - end) < 1e-9]
    solid = [r for r in round_fills["3d"] if r["wall"] == wall and abs(r["time"] - end) < 1e-9]
    for low, _, count, _, _, gap in depth_band_gaps(solid, section, bands):
        assert count >= 20
        assert abs(gap) < 0.03, (wall, low, gap)


def test_a_square_bin_fills_as_janssen_says(shared_dir, comm):
    """A 1 m square bin on a flat floor filled 2 m deep, elastic (Janssen's K = nu / (1 - nu)
    of a confined fill), walls mu_w = 0.4, gravity ramped over 1 s: each face's facet-mean
    pressure away from the corner lines, averaged over depth bands from a quarter to three
    quarters of the fill, is Janssen's with A/U = a/4 to 10%. The corners are edges of the
    bin wall, where each facet keeps its own normal and history; the fill is in equilibrium."""
    scene = _scene(shape="rectangular", hopper="flat", bottom="floor", fill=2.0, size=0.15,
                   wall=FRICTION)
    result = run_scene(scene, shared_dir / "square-bin", comm, quiet=True)
    assert result.summary["equilibrium_error"] < 1e-3
    rows = [r for r in read_csv(result.directory / "wall_pressure.csv")
            if r["wall"] == "bin_wall"]
    x, y, z, p = (np.array([r[k] for r in rows]) for k in ("x", "y", "z", "p_n_facet"))
    half = 0.5 * scene.geometry.bin_width
    along = np.where(np.abs(np.abs(x) - half) < 1e-9, np.abs(y), np.abs(x))
    away = half - along > 0.15  # from the corner lines
    depth = z.max() - z
    material = scene.material
    for band in scene.geometry.fill_height * np.linspace(0.25, 0.75, 5):
        near = away & (np.abs(depth - band) < 0.075)
        assert near.sum() >= 8
        expected = janssen_pressure(band, material.rho, 9.81, half / 2, 0.4,
                                    material.lateral_pressure_ratio)
        assert np.mean(p[near]) == pytest.approx(expected, rel=0.10), band


def test_the_wall_map_cells_hold_their_stations_mean():
    """outputs.wall_map: a field linear in z and periodic in theta, sampled at scattered
    stations, comes back per grid cell as its stations' mean (to the cell's spread), and a
    cell without a station is blank, not zero."""
    from hopper_fenicsx.outputs.wall_map import THETA_BINS, _binned_means
    rng = np.random.default_rng(3)
    theta = rng.uniform(0.0, 180.0, 4000)  # half the wall: the other half's cells are blank
    z = rng.uniform(0.0, 2.0, 4000)
    p = 3.0 * z + np.cos(np.radians(theta))
    theta_edges, z_edges, grid = _binned_means(theta, z, p)
    assert grid.shape == (len(z_edges) - 1, THETA_BINS)
    assert np.isnan(grid[:, THETA_BINS // 2:]).all()
    centres_z = 0.5 * (z_edges[1:] + z_edges[:-1])[:, None]
    centres_t = 0.5 * (theta_edges[1:] + theta_edges[:-1])[None, :THETA_BINS // 2]
    expected = 3.0 * centres_z + np.cos(np.radians(centres_t))
    cell = 3.0 * np.diff(z_edges).max() + np.radians(360.0 / THETA_BINS)
    assert np.abs(grid[:, :THETA_BINS // 2] - expected).max() < 0.5 * cell


def test_the_wall_map_shows_a_floor_in_plan_and_a_wall_unrolled():
    """A horizontal wall's heights are one to round-off: unrolled over (theta, z) its cells
    would bin that noise, so it is binned over (x, y), each cell its stations' mean."""
    from hopper_fenicsx.outputs.wall_map import _binned_means, _is_level
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-0.5, 0.5, (2, 3000))
    assert _is_level(x, y, 1e-17 * rng.normal(size=3000))
    assert not _is_level(x, y, rng.uniform(0.0, 0.01, 3000))
    p = 2.0 + x - 0.5 * y
    x_edges, y_edges, grid = _binned_means(x, y, p, (x.min(), x.max()), 12, 12)
    assert grid.shape == (12, 12) and not np.isnan(grid).any()
    centres = np.meshgrid(0.5 * (x_edges[1:] + x_edges[:-1]),
                          0.5 * (y_edges[1:] + y_edges[:-1]))
    cell = 1.5 * max(np.diff(x_edges).max(), np.diff(y_edges).max())
    assert np.abs(grid - (2.0 + centres[0] - 0.5 * centres[1])).max() < 0.5 * cell


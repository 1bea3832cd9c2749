"""The gmsh bin-hopper geometry and the default meshes (gmsh + numpy only)."""

import math
from pathlib import Path

import numpy as np
import pytest

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.mesh.geometry import (
    BOUNDARY_TAGS,
    DEFAULT_MESHES,
    BinHopper,
    physical_names,
    write_msh,
)
from hopper_fenicsx.scene.geometry import HOPPER_WALL, OUTLET

MESH_DIR = Path(__file__).resolve().parent.parent / "meshes"


def read_msh41(path):
    """Minimal ASCII msh 4.1 reader.

    Returns (coords[N, 3], node index by tag, {(dim, physical tag): [element
    node-tag arrays]}) for the triangle (type 2) and line (type 1) elements.
    """
    lines = Path(path).read_text().splitlines()
    pos = {line.strip(): i for i, line in enumerate(lines) if line.startswith("$")}
    assert lines[pos["$MeshFormat"] + 1].split()[:2] == ["4.1", "0"], "ASCII msh 4.1 expected"

    # entity (dim, tag) -> physical tags
    i = pos["$Entities"] + 1
    counts = [int(c) for c in lines[i].split()]
    i += 1
    entity_phys = {}
    for dim, count in enumerate(counts):
        for _ in range(count):
            fields = lines[i].split()
            i += 1
            tag = int(fields[0])
            k = 4 if dim == 0 else 7
            nphys = int(fields[k])
            entity_phys[(dim, tag)] = [int(t) for t in fields[k + 1 : k + 1 + nphys]]

    i = pos["$Nodes"] + 1
    nblocks, nnodes = (int(c) for c in lines[i].split()[:2])
    i += 1
    tags, coords = [], []
    for _ in range(nblocks):
        _, _, parametric, n = (int(c) for c in lines[i].split())
        assert parametric == 0
        i += 1
        tags += [int(lines[i + j]) for j in range(n)]
        coords += [[float(c) for c in lines[i + n + j].split()] for j in range(n)]
        i += 2 * n
    assert len(tags) == nnodes
    index = {tag: k for k, tag in enumerate(tags)}

    i = pos["$Elements"] + 1
    nblocks = int(lines[i].split()[0])
    i += 1
    groups = {}
    for _ in range(nblocks):
        dim, etag, etype, n = (int(c) for c in lines[i].split())
        i += 1
        assert etype in (1, 2), f"unexpected element type {etype}"
        conn = np.array([[index[int(t)] for t in lines[i + j].split()[1:]] for j in range(n)])
        i += n
        for phys in entity_phys[(dim, etag)]:
            groups.setdefault((dim, phys), []).append(conn)
    groups = {key: np.vstack(blocks) for key, blocks in groups.items()}
    return np.array(coords), groups


def triangle_areas(x, tri):
    a, b, c = x[tri[:, 0]], x[tri[:, 1]], x[tri[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def segment_lengths(x, seg):
    return np.linalg.norm(x[seg[:, 1]] - x[seg[:, 0]], axis=1)


@pytest.fixture(scope="module", params=sorted(DEFAULT_MESHES))
def default_mesh(request):
    name = request.param
    path = MESH_DIR / f"{name}.msh"
    assert path.exists(), f"{path} missing: run /usr/bin/python3 -m hopper_fenicsx.mesh.geometry"
    return DEFAULT_MESHES[name], path


def test_default_meshes_match_their_geometry():
    assert DEFAULT_MESHES["bin_hopper_full"] == BinHopper()
    assert DEFAULT_MESHES["bin_hopper_half"] == BinHopper(model="half")


def test_physical_names_and_tags(default_mesh):
    geom, path = default_mesh
    expected = {"granular": (2, 1), "bin_wall": (1, 1), "hopper_wall": (1, 2), "outlet": (1, 3), "top": (1, 4)}
    if geom.model == "half":
        expected["symmetry"] = (1, 5)
    assert physical_names(path) == expected
    _, groups = read_msh41(path)
    assert set(groups) == set(expected.values())


def test_nodes_inside_shape_and_area(default_mesh):
    geom, path = default_mesh
    x, groups = read_msh41(path)
    eps = 1e-12
    assert np.all(np.abs(x[:, 2]) < eps)
    assert np.all(x[:, 1] >= -eps) and np.all(x[:, 1] <= geom.top_y + eps)
    assert np.all(x[:, 0] >= geom.x_min - eps) and np.all(x[:, 0] <= geom.x_max + eps)
    tan = math.tan(math.radians(geom.half_angle))
    half_width = np.where(x[:, 1] < geom.hopper_height, geom.outlet_width / 2 + x[:, 1] * tan, geom.bin_width / 2)
    assert np.all(np.abs(x[:, 0]) <= half_width + 1e-12)
    # the extreme points are reached
    assert x[:, 1].max() == pytest.approx(geom.top_y, abs=1e-12)
    assert x[:, 0].min() == pytest.approx(geom.x_min, abs=1e-12)

    areas = triangle_areas(x, groups[(2, 1)])
    assert np.all(np.abs(areas) > 0)
    assert np.all(np.sign(areas) == np.sign(areas[0])), "inconsistent triangle orientation"
    assert abs(np.abs(areas).sum() - geom.area) <= 1e-10 * geom.area


def test_boundary_lengths(default_mesh):
    geom, path = default_mesh
    x, groups = read_msh41(path)
    half = geom.model == "half"
    sides = 1 if half else 2
    outlet = segment_lengths(x, groups[(1, BOUNDARY_TAGS["outlet"])]).sum()
    assert outlet == pytest.approx(geom.outlet_width / (2 if half else 1), rel=1e-12)
    top = segment_lengths(x, groups[(1, BOUNDARY_TAGS["top"])]).sum()
    assert top == pytest.approx(geom.bin_width / (2 if half else 1), rel=1e-12)
    bin_wall = segment_lengths(x, groups[(1, BOUNDARY_TAGS["bin_wall"])]).sum()
    assert bin_wall == pytest.approx(sides * geom.fill_height, rel=1e-12)
    slant = geom.hopper_height / math.cos(math.radians(geom.half_angle))
    hopper = segment_lengths(x, groups[(1, BOUNDARY_TAGS[HOPPER_WALL])]).sum()
    assert hopper == pytest.approx(sides * slant, rel=1e-12)
    if half:
        sym_nodes = np.unique(groups[(1, BOUNDARY_TAGS["symmetry"])])
        assert np.all(np.abs(x[sym_nodes, 0]) < 1e-14)
        sym = segment_lengths(x, groups[(1, BOUNDARY_TAGS["symmetry"])]).sum()
        assert sym == pytest.approx(geom.top_y, rel=1e-12)
    outlet_nodes = np.unique(groups[(1, BOUNDARY_TAGS["outlet"])])
    assert np.all(np.abs(x[outlet_nodes, 1]) < 1e-14)


def test_properties():
    g = BinHopper(bin_width=1.0, fill_height=2.0, half_angle=45.0, outlet_width=0.2)
    assert g.hopper_height == pytest.approx(0.4)
    assert g.transition_y == g.hopper_height
    assert g.top_y == pytest.approx(2.4)
    assert g.area == pytest.approx(0.5 * 1.2 * 0.4 + 2.0)
    assert BinHopper(half_angle=45.0, outlet_width=0.2, model="half").area == pytest.approx(g.area / 2)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"bin_width": 0.0}, "geometry.bin_width"),
        ({"bin_width": -1.0}, "geometry.bin_width"),
        ({"fill_height": 0.0}, "geometry.fill_height"),
        ({"half_angle": 0.0}, "geometry.half_angle"),
        ({"half_angle": 90.0}, "geometry.half_angle"),
        ({"outlet_width": 0.0}, "geometry.outlet_width"),
        ({"outlet_width": 1.0}, "geometry.outlet_width"),
        ({"outlet_width": 1.5}, "geometry.outlet_width"),
        ({"mesh_size": 0.0}, "geometry.mesh_size"),
        ({"mesh_size": 0.6}, "geometry.mesh_size"),
        ({"fill_height": 0.5, "mesh_size": 0.3}, "geometry.mesh_size"),
        ({"outlet_refinement": 0.0}, "geometry.outlet_refinement"),
        ({"outlet_refinement": 1.2}, "geometry.outlet_refinement"),
        ({"model": "quarter"}, "geometry.model"),
        ({"outlet_offset": -0.1}, "geometry.outlet_offset"),
        ({"outlet_offset": 0.41}, "geometry.outlet_offset"),
        ({"outlet_offset": 0.1, "model": "half"}, "geometry.outlet_offset"),
    ],
)
def test_validation_names_the_field(kwargs, field):
    with pytest.raises(SceneError) as info:
        BinHopper(**kwargs)
    assert info.value.field == field
    assert str(info.value).startswith(field)


def test_outlet_wider_than_bin_message():
    with pytest.raises(SceneError, match="smaller than the bin width"):
        BinHopper(bin_width=1.0, outlet_width=1.0)


@pytest.mark.parametrize("offset", [0.25, 0.4])
def test_an_offset_outlet_shears_the_hopper(tmp_path, offset):
    """An eccentric outlet (the plane counterpart of docs/eccentric-discharge.md) moves the
    outlet's ends by the offset and keeps the area (a sheared trapezoid); the hopper walls'
    lengths follow from wall_angles, the right one vertical at the largest offset."""
    geom = BinHopper(outlet_offset=offset, mesh_size=0.1)
    x, groups = read_msh41(write_msh(geom, tmp_path / "offset.msh"))
    outlet = x[np.unique(groups[(1, BOUNDARY_TAGS[OUTLET])]), 0]
    assert (outlet.min(), outlet.max()) == pytest.approx(
        (offset - 0.5 * geom.outlet_width, offset + 0.5 * geom.outlet_width), abs=1e-12)
    assert np.abs(triangle_areas(x, groups[(2, 1)])).sum() == pytest.approx(geom.area, rel=1e-10)
    left, right = geom.wall_angles
    assert left > geom.half_angle > right
    slants = sum(geom.hopper_height / math.cos(math.radians(a)) for a in (left, right))
    hopper = segment_lengths(x, groups[(1, BOUNDARY_TAGS[HOPPER_WALL])]).sum()
    assert hopper == pytest.approx(slants, rel=1e-12)
    assert (right == pytest.approx(0.0, abs=1e-12)) == (offset == geom.max_offset)


def test_refined_mesh_is_finer_near_outlet(tmp_path):
    kwargs = dict(mesh_size=0.05, model="half")
    uniform = BinHopper(outlet_refinement=1.0, **kwargs)
    refined = BinHopper(outlet_refinement=0.3, **kwargs)
    near = {}
    for label, geom in (("uniform", uniform), ("refined", refined)):
        path = write_msh(geom, tmp_path / f"{label}.msh")
        x, groups = read_msh41(path)
        tri = groups[(2, 1)]
        assert abs(np.abs(triangle_areas(x, tri)).sum() - geom.area) <= 1e-10 * geom.area
        centroid = x[tri].mean(axis=1)
        close = np.hypot(centroid[:, 0], centroid[:, 1]) < 0.1
        edges = np.hstack([np.linalg.norm(x[tri[:, a]] - x[tri[:, b]], axis=1)[:, None] for a, b in ((0, 1), (1, 2), (2, 0))])
        near[label] = (edges[close].mean(), len(groups[(1, BOUNDARY_TAGS["outlet"])]))
    assert near["refined"][0] < 0.6 * near["uniform"][0]
    assert near["refined"][1] > 2 * near["uniform"][1]


def test_write_msh_repeatable_and_deterministic(tmp_path):
    geom = BinHopper(mesh_size=0.1, outlet_refinement=0.5)
    a = write_msh(geom, tmp_path / "a.msh")
    b = write_msh(geom, tmp_path / "b.msh")
    assert a == tmp_path / "a.msh"
    assert a.read_text() == b.read_text()


def test_write_msh_inside_caller_session(tmp_path):
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("caller")
        write_msh(BinHopper(mesh_size=0.1), tmp_path / "c.msh")
        # the caller's session survives, with its model current again
        assert gmsh.model.getCurrent() == "caller"
        assert gmsh.option.getString("General.Version")
    finally:
        gmsh.finalize()
    assert physical_names(tmp_path / "c.msh")["outlet"] == (1, 3)

"""The three-dimensional silo (scene/geometry_3d, mesh/geometry_3d): meshed volume and
role areas against the closed forms, the tags, the offset outlet, dolfinx's reading,
validation and determinism. Coarse meshes (h = 0.1 m on a 1 m silo)."""
import math
from pathlib import Path

import numpy as np
import pytest

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.mesh.geometry import write_msh
from hopper_fenicsx.mesh.geometry_3d import (BOUNDARY_TAGS_3D, expected_names, is_silo_mesh,
                                             write_msh_3d)
from hopper_fenicsx.scene.geometry import BinHopper
from hopper_fenicsx.scene.geometry_3d import Silo3D

MESH_DIR = Path(__file__).resolve().parent.parent / "meshes"
RECT = dict(shape="rectangular", bin_depth=0.8, outlet_depth=0.1)
CASES = {
    "round": Silo3D(),
    "round_half_offset": Silo3D(outlet_offset=0.2),
    "round_full_offset": Silo3D(outlet_offset=0.4),
    "pyramid": Silo3D(**RECT),
    "pyramid_half_offset": Silo3D(**RECT, outlet_offset=0.2),
    "pyramid_full_offset": Silo3D(**RECT, outlet_offset=0.4),
    "wedge_half_offset": Silo3D(**{**RECT, "outlet_depth": 0.8}, outlet_offset=0.2),
    "flat_round_offset": Silo3D(hopper="flat", outlet_offset=0.2),
    "flat_rect_full_offset": Silo3D(shape="rectangular", hopper="flat", outlet_offset=0.4),
}


def read_msh41(path):
    """(coords[N, 3], {physical name: connectivity}) of an ASCII msh 4.1 file of
    tetrahedra (type 4) and triangles (type 2)."""
    lines = Path(path).read_text().splitlines()
    pos = {line.strip(): i for i, line in enumerate(lines) if line.startswith("$")}
    i = pos["$PhysicalNames"] + 1
    names = {}
    for line in lines[i + 1:i + 1 + int(lines[i])]:
        dim, tag, name = line.split(maxsplit=2)
        names[(int(dim), int(tag))] = name.strip('"')
    i = pos["$Entities"] + 1
    counts = [int(c) for c in lines[i].split()]
    i += 1
    phys = {}
    for dim, count in enumerate(counts):
        for fields in (lines[i + j].split() for j in range(count)):
            k = 4 if dim == 0 else 7
            phys[(dim, int(fields[0]))] = [int(t) for t in fields[k + 1:k + 1 + int(fields[k])]]
        i += count
    i = pos["$Nodes"] + 1
    blocks = int(lines[i].split()[0])
    i += 1
    tags, coords = [], []
    for _ in range(blocks):
        n = int(lines[i].split()[3])
        tags += [int(t) for t in lines[i + 1:i + 1 + n]]
        coords += [[float(c) for c in row.split()] for row in lines[i + 1 + n:i + 1 + 2 * n]]
        i += 1 + 2 * n
    index = {tag: k for k, tag in enumerate(tags)}
    i = pos["$Elements"] + 1
    blocks = int(lines[i].split()[0])
    i += 1
    groups = {}
    for _ in range(blocks):
        dim, entity, etype, n = (int(c) for c in lines[i].split())
        assert etype in (2, 4), f"unexpected element type {etype}"
        conn = np.array([[index[int(t)] for t in row.split()[1:]] for row in lines[i + 1:i + 1 + n]])
        i += 1 + n
        for tag in phys[(dim, entity)]:
            groups.setdefault(names[(dim, tag)], []).append(conn)
    return np.array(coords), {name: np.vstack(c) for name, c in groups.items()}


def tet_volumes(x, tet):
    a, b, c, d = (x[tet[:, k]] for k in range(4))
    return np.abs(np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)) / 6.0


def tri_areas(x, tri):
    a, b, c = (x[tri[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def longest_edges(x, tri):
    return np.max([np.linalg.norm(x[tri[:, k]] - x[tri[:, (k + 1) % 3]], axis=1)
                   for k in range(3)], axis=0)


def curvature_radius(silo, points):
    """A lower bound of the radius of curvature of a round silo's walls at `points`: the
    radius of the horizontal section through them (the bin's, or the cone's at z)."""
    R, r, H = 0.5 * silo.bin_width, 0.5 * silo.outlet_width, silo.hopper_height
    z = np.clip(points[:, 2], 0.0, H if H else 0.0)
    return r + (R - r) * z / H if H else np.full(len(points), R)


def deficit_bounds(silo, x, groups):
    """Upper bounds of the faceted mesh's relative shortfalls (volume, each role's area).

    A facet with edges up to s on a wall of curvature radius rho departs from it by at most
    the sagitta s^2 / (8 rho) and tilts against it by up to s / (2 rho), so its area falls
    short of the wall's by at most (s / rho)^2 / 8 of it. A disc's rim of chords up to s
    spans angles phi <= 2 asin(s / 2R), each losing (phi - sin phi) R^2 / 2, at most
    phi^2 / 6 of the disc. Rectangular silos are exact (round-off)."""
    if not silo.is_round:
        return 1e-12, {role: 1e-12 for role in silo.roles}
    bounds, volume = {}, 0.0
    for role in ("bin_wall", "hopper_wall"):
        if role in groups:
            tri = groups[role]
            s = longest_edges(x, tri)
            rho = np.min([curvature_radius(silo, x[tri[:, k]]) for k in range(3)], axis=0)
            area = tri_areas(x, tri)
            bounds[role] = float(np.sum(area * (s / rho) ** 2 / 8) / area.sum())
            volume += float(np.sum(area * s ** 2 / (8 * rho)))
    for role, radius in (("top", silo.bin_width / 2), ("outlet", silo.outlet_width / 2),
                         ("floor", silo.bin_width / 2)):
        if role in groups:
            s = longest_edges(x, groups[role]).max()
            bounds[role] = (2 * math.asin(min(1.0, s / (2 * radius)))) ** 2 / 6
    if "floor" in bounds:  # the floor loses at its outer rim and gains at the orifice's
        bounds["floor"] *= (silo.bin_width ** 2 + silo.outlet_width ** 2) / (
            silo.bin_width ** 2 - silo.outlet_width ** 2)
    return volume / silo.volume, bounds


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("silo3d")
    out = {}
    for name, silo in CASES.items():
        path = write_msh_3d(silo, folder / f"{name}.msh")
        out[name] = (silo, path, *read_msh41(path))
    return out


@pytest.mark.parametrize("name", sorted(CASES))
def test_volume_and_role_areas_against_closed_forms(meshes, name):
    silo, path, x, groups = meshes[name]
    volume_bound, area_bounds = deficit_bounds(silo, x, groups)
    shortfall = 1 - tet_volumes(x, groups["granular"]).sum() / silo.volume
    assert -1e-12 <= shortfall <= volume_bound
    assert set(groups) == {"granular", *silo.roles}
    for role, exact in silo.role_areas().items():
        shortfall = 1 - tri_areas(x, groups[role]).sum() / exact
        if role == "floor":  # loses at the wall, gains at the orifice: either sign
            assert abs(shortfall) <= area_bounds[role], role
        else:
            assert -1e-12 <= shortfall <= area_bounds[role], (role, shortfall)


def test_shortfalls_shrink_as_h_squared(tmp_path):
    """The round silo with a fully offset outlet at h and h / 2: the volume's and the
    walls' shortfalls fall by about 4 (at least 2.8)."""
    errors = []
    for h in (0.1, 0.05):
        silo = Silo3D(outlet_offset=0.4, mesh_size=h)
        x, groups = read_msh41(write_msh_3d(silo, tmp_path / f"h{h}.msh"))
        areas = silo.role_areas()
        errors.append([1 - tet_volumes(x, groups["granular"]).sum() / silo.volume]
                      + [1 - tri_areas(x, groups[r]).sum() / areas[r]
                         for r in ("bin_wall", "hopper_wall", "top")])
    ratios = np.array(errors[0]) / np.array(errors[1])
    assert np.all(ratios > 2.8) and np.all(ratios < 6), ratios


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_exterior_facet_has_exactly_one_role(meshes, name):
    silo, _, x, groups = meshes[name]
    faces = np.sort(np.vstack([groups["granular"][:, [a, b, c]]
                               for a, b, c in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3))]), axis=1)
    unique, counts = np.unique(faces, axis=0, return_counts=True)
    exterior = {tuple(f) for f in unique[counts == 1]}
    tagged = [tuple(f) for role in silo.roles for f in np.sort(groups[role], axis=1)]
    assert len(tagged) == len(set(tagged)), "a facet has two roles"
    assert set(tagged) == exterior


@pytest.mark.parametrize("name", sorted(CASES))
def test_outlet_lies_at_the_offset(meshes, name):
    silo, _, x, groups = meshes[name]
    tri = groups["outlet"]
    nodes = x[np.unique(tri)]
    assert np.all(np.abs(nodes[:, 2]) < 1e-14)
    area = tri_areas(x, tri)
    centroid = (x[tri].mean(axis=1) * area[:, None]).sum(axis=0) / area.sum()
    # a polygon inscribed in the circle: its centroid moves by O(h^2 / d) at most
    tol = 1e-12 if not silo.is_round else 0.1 * silo.mesh_size ** 2 / silo.outlet_width
    assert centroid[0] == pytest.approx(silo.outlet_offset, abs=tol)
    assert abs(centroid[1]) <= tol
    if silo.is_round:
        radius = np.hypot(nodes[:, 0] - silo.outlet_offset, nodes[:, 1])
        assert radius.max() == pytest.approx(silo.outlet_width / 2, rel=1e-9)
    else:
        assert nodes[:, 0].min() == pytest.approx(silo.outlet_offset - silo.outlet_width / 2)
        assert nodes[:, 0].max() == pytest.approx(silo.outlet_offset + silo.outlet_width / 2)


@pytest.mark.parametrize("name", ["round_full_offset", "flat_rect_full_offset"])
def test_dolfinx_reads_mesh_and_facet_tags(meshes, name):
    from mpi4py import MPI
    import dolfinx
    import ufl
    from hopper_fenicsx.platform import compat
    silo, path, x, groups = meshes[name]
    mesh, _, facet_tags = compat.read_msh(str(path), MPI.COMM_SELF, gdim=3)
    assert mesh.topology.dim == 3 and mesh.geometry.dim == 3
    assert set(np.unique(facet_tags.values)) == {BOUNDARY_TAGS_3D[r] for r in silo.roles}
    one = dolfinx.fem.Constant(mesh, 1.0)
    volume = dolfinx.fem.assemble_scalar(dolfinx.fem.form(one * ufl.dx(domain=mesh)))
    assert volume == pytest.approx(tet_volumes(x, groups["granular"]).sum(), rel=1e-12)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=facet_tags)
    for role in silo.roles:
        area = dolfinx.fem.assemble_scalar(dolfinx.fem.form(one * ds(BOUNDARY_TAGS_3D[role])))
        assert area == pytest.approx(tri_areas(x, groups[role]).sum(), rel=1e-12), role


def test_closed_forms():
    s = Silo3D(bin_width=2.0, outlet_width=0.4, half_angle=45.0, fill_height=3.0)
    R, r, H = 1.0, 0.2, 0.8
    assert s.hopper_height == pytest.approx(H)
    assert s.top_z == pytest.approx(3.8)
    assert s.volume == pytest.approx(math.pi * H * (R * R + R * r + r * r) / 3 + math.pi * 3.0)
    assert s.role_areas()["hopper_wall"] == pytest.approx(math.pi * (R + r) * math.hypot(H, R - r))
    assert s.hydraulic_radius == pytest.approx(0.5)
    offset = Silo3D(bin_width=2.0, outlet_width=0.4, half_angle=45.0, fill_height=3.0,
                    outlet_offset=0.8)
    assert offset.volume == pytest.approx(s.volume)  # Cavalieri
    assert offset.wall_angles == pytest.approx((0.0, math.degrees(math.atan(2.0))))
    assert offset.role_areas()["hopper_wall"] > s.role_areas()["hopper_wall"]
    box = Silo3D(shape="rectangular", bin_width=2.0, bin_depth=1.0, outlet_width=0.4,
                 outlet_depth=1.0, half_angle=45.0)
    assert box.wedge and box.hydraulic_radius == pytest.approx(2.0 / 6.0)
    walls = 2 * 1.0 * math.hypot(0.8, 0.8) + 2 * (2.0 + 0.4) / 2 * 0.8  # sloped + end walls
    assert box.role_areas()["hopper_wall"] == pytest.approx(walls)
    assert box.volume == pytest.approx(0.5 * (2.0 + 0.4) * 0.8 * 1.0 + 2.0)
    square = Silo3D(shape="rectangular", outlet_width=0.2)  # outlet_depth 0: equal angles
    assert square.outlet_y == pytest.approx(0.2) and not square.wedge
    flat = Silo3D(hopper="flat", outlet_offset=0.3)
    assert flat.hopper_height == 0.0 and flat.roles == ("bin_wall", "outlet", "top", "floor")
    assert flat.role_areas()["floor"] == pytest.approx(math.pi * (0.25 - 0.01))


@pytest.mark.parametrize("kwargs, field", [
    ({"shape": "oval"}, "geometry.shape"),
    ({"hopper": "pyramid"}, "geometry.hopper"),
    ({"bin_width": 0.0}, "geometry.bin_width"),
    ({"bin_depth": 0.5}, "geometry.bin_depth"),  # a round bin
    ({"shape": "rectangular", "bin_depth": -1.0}, "geometry.bin_depth"),
    ({"fill_height": -1.0}, "geometry.fill_height"),
    ({"half_angle": 90.0}, "geometry.half_angle"),
    ({"half_angle": 1e-9}, "geometry.half_angle"),
    ({"outlet_width": 1.0}, "geometry.outlet_width"),
    ({"outlet_depth": 0.1}, "geometry.outlet_depth"),  # a round outlet
    ({"shape": "rectangular", "outlet_depth": 1.2}, "geometry.outlet_depth"),
    ({"shape": "rectangular", "bin_depth": 0.5, "outlet_width": 0.2}, "geometry.outlet_depth"),
    ({"outlet_offset": -0.1}, "geometry.outlet_offset"),
    ({"outlet_offset": 0.41}, "geometry.outlet_offset"),
    ({"hopper": "flat", "outlet_offset": 0.35}, "geometry.outlet_offset"),
    ({"hopper": "flat", "outlet_width": 0.85}, "geometry.outlet_width"),
    ({"mesh_size": 0.6}, "geometry.mesh_size"),
    ({"mesh_size": 0.004}, "geometry.mesh_size"),
    ({"outlet_refinement": 0.0}, "geometry.outlet_refinement"),
    ({"mesh_size": 0.02, "outlet_refinement": 0.01}, "geometry.outlet_refinement"),
])
def test_validation_names_the_field(kwargs, field):
    with pytest.raises(SceneError) as info:
        Silo3D(**kwargs)
    assert info.value.field == field and str(info.value).startswith(field)


def test_from_table():
    silo = Silo3D.from_table({"shape": "rectangular", "bin_width": 2, "outlet_offset": 0.5})
    assert silo == Silo3D(shape="rectangular", bin_width=2.0, outlet_offset=0.5)
    for table, field in (({"diameter": 1.0}, "geometry.diameter"),
                         ({"bin_width": "wide"}, "geometry.bin_width")):
        with pytest.raises(SceneError) as info:
            Silo3D.from_table(table)
        assert info.value.field == field


def test_cell_estimate_brackets_gmsh(meshes, tmp_path):
    """The uniform estimate within 20% of what gmsh makes; the refined one an upper bound."""
    for name in ("round", "pyramid", "flat_round_offset"):
        silo, _, _, groups = meshes[name]
        assert 0.8 <= len(groups["granular"]) / silo.estimated_cells <= 1.0, name
    refined = Silo3D(outlet_refinement=0.3)
    _, groups = read_msh41(write_msh_3d(refined, tmp_path / "refined.msh"))
    assert 0.4 <= len(groups["granular"]) / refined.estimated_cells <= 1.0


def test_refinement_at_the_rims(meshes, tmp_path):
    silo = Silo3D(outlet_refinement=0.3)
    x, groups = read_msh41(write_msh_3d(silo, tmp_path / "refined.msh"))
    _, _, x1, groups1 = meshes["round"]
    for role in ("outlet", "top"):  # the outlet's rim; the top, far from both rims, is not
        fine, coarse = (longest_edges(p, g[role]).mean() for p, g in ((x, groups), (x1, groups1)))
        assert (fine < 0.6 * coarse) if role == "outlet" else (fine > 0.9 * coarse)
    ring = groups["bin_wall"][np.all(x[groups["bin_wall"]][:, :, 2] < silo.transition_z + 0.05, axis=1)]
    assert longest_edges(x, ring).mean() < 0.6 * silo.mesh_size


def test_deterministic_and_refuses_foreign_files(tmp_path):
    silo = CASES["round_full_offset"]
    a, b = write_msh_3d(silo, tmp_path / "a.msh"), write_msh_3d(silo, tmp_path / "b.msh")
    assert a.read_bytes() == b.read_bytes()
    assert is_silo_mesh(a, silo) and not is_silo_mesh(a, Silo3D(hopper="flat"))
    write_msh_3d(CASES["round"], a)  # its own mesh: replaced
    assert is_silo_mesh(a, CASES["round"])
    foreign = tmp_path / "notes.msh"
    foreign.write_text("$MeshFormat\nmy notes\n")
    plane = write_msh(BinHopper(mesh_size=0.2), tmp_path / "plane.msh")
    for path in (foreign, plane, tmp_path):
        before = path.read_bytes() if path.is_file() else None
        with pytest.raises(FileExistsError):
            write_msh_3d(silo, path)
        assert before is None or path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.msh", "b.msh", "notes.msh",
                                                           "plane.msh"]


def test_inside_a_callers_gmsh_session(tmp_path):
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("caller")
        write_msh_3d(Silo3D(mesh_size=0.2), tmp_path / "c.msh")
        assert gmsh.model.getCurrent() == "caller"
    finally:
        gmsh.finalize()
    assert is_silo_mesh(tmp_path / "c.msh", Silo3D(mesh_size=0.2))


def test_stored_default_mesh():
    """meshes/silo_3d_round.msh is Silo3D()'s mesh (regenerate: README in docs)."""
    path = MESH_DIR / "silo_3d_round.msh"
    assert path.stat().st_size < 1_000_000
    silo = Silo3D()
    assert is_silo_mesh(path, silo)
    x, groups = read_msh41(path)
    volume_bound, _ = deficit_bounds(silo, x, groups)
    assert 0 <= 1 - tet_volumes(x, groups["granular"]).sum() / silo.volume <= volume_bound
    assert expected_names(silo) == {"granular": (3, 1), "bin_wall": (2, 1),
                                    "hopper_wall": (2, 2), "outlet": (2, 3), "top": (2, 4)}

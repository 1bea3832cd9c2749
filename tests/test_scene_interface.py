"""The scene interface beyond the bin-hopper: reactions on every boundary, the tension
cut-off, mesh-script parameters, an initial velocity, and the total stress in the XDMF."""
import textwrap
import tomllib

import numpy as np
import pytest

from hopper_fenicsx import load_scene, run_scene, scene_from_dict
from hopper_fenicsx.outputs.io import REACTION_COLUMNS, read_csv
from hopper_fenicsx.cli.main import main

RHO, G = 1600.0, 9.81


def exits_naming(capsys, tmp_path, field, *overrides, scene="fill", flags=()):
    """run.py SCENE --set ... exits 2 with one line naming `field`, and writes nothing."""
    out = tmp_path / "out"
    arguments = [str(scene), "-o", str(out), "-q", *flags]
    for override in overrides:
        arguments += ["--set", override]
    status = main(arguments)
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) == 1 and err[0].startswith(f"error: {field}"), err
    assert not out.exists() and not out.with_name("out.partial").exists()
    return err[0]


# --- (a) reactions ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fill_reactions(shared_dir, comm):
    scene = load_scene("fill", ["output.xdmf=false", "output.figures=false"])
    result = run_scene(scene, shared_dir / "fill", comm, quiet=True)
    return scene, result, read_csv(result.directory / "reactions.csv")


@pytest.mark.parallel
def test_reactions_csv_has_a_row_per_boundary_and_output_time(fill_reactions):
    scene, result, rows = fill_reactions
    text = (result.directory / "reactions.csv").read_text().splitlines()
    assert text[0].split(",") == REACTION_COLUMNS
    times = sorted({r["time"] for r in rows})
    assert times[-1] == pytest.approx(scene.time.t_end)
    for t in times:
        assert sorted(r["boundary"] for r in rows if r["time"] == t) == sorted(scene.boundaries)


@pytest.mark.parallel
def test_reactions_balance_the_weight(fill_reactions):
    _, result, rows = fill_reactions
    weight = result.summary["weight"]
    end = {r["boundary"]: r for r in rows if r["time"] == max(x["time"] for x in rows)}
    assert abs(sum(r["Fy"] for r in end.values()) - weight) < 1e-3 * weight
    assert abs(sum(r["Fx"] for r in end.values())) < 1e-3 * weight
    # summary.json's vertical reactions are the same numbers.
    for name, fy in result.summary["reactions_vertical"].items():
        assert end[name]["Fy"] == pytest.approx(fy, rel=1e-9, abs=1e-9 * weight)


@pytest.mark.parallel
def test_reaction_signs(fill_reactions):
    _, result, rows = fill_reactions
    weight = result.summary["weight"]
    end = {r["boundary"]: r for r in rows if r["time"] == max(x["time"] for x in rows)}
    gate, top = end["outlet"], end["top"]
    assert gate["Fy"] > 0.01 * weight  # the closed gate carries the fill up
    assert gate["F_normal"] == pytest.approx(gate["Fy"])  # its outward normal is -y
    assert [top[k] for k in REACTION_COLUMNS[2:]] == [0.0] * 4  # traction-free
    for wall in ("bin_wall", "hopper_wall"):
        # Each wall pushes on the material (both sides of the full model add up), and its
        # friction holds the fill up: positive up the wall, at most mu_w times the push.
        assert end[wall]["F_normal"] > 0.05 * weight
        assert 0 < end[wall]["F_tangential"] <= 0.4 * end[wall]["F_normal"] * (1 + 1e-6)
    # The vertical bin walls: the tangent up the wall is +y.
    assert end["bin_wall"]["F_tangential"] == pytest.approx(end["bin_wall"]["Fy"])


# --- (b) tension cut-off -------------------------------------------------------------------
def test_tension_cutoff_round_trips():
    scene = load_scene("fill", ["material.c=1000", "material.tension_cutoff=500"])
    again = scene_from_dict(tomllib.loads(scene.to_toml()), base_dir=scene.base_dir)
    assert again == scene and again.material.tension_cutoff_or_none == 500.0
    default = load_scene("fill").material
    assert default.tension_cutoff == -1.0 and default.tension_cutoff_or_none is None


@pytest.mark.parametrize("overrides", [
    ["material.tension_cutoff=-5"],
    ["material.c=1000", "material.phi=30", "material.tension_cutoff=2000"],  # apex 1732 Pa
    ["material.model=elastic", "material.tension_cutoff=0"],  # no yield surface to cut
])
def test_bad_tension_cutoff_exits_2(tmp_path, capsys, overrides):
    exits_naming(capsys, tmp_path, "material.tension_cutoff", *overrides)


# --- (c) mesh parameters -------------------------------------------------------------------
RECTANGLE = '''
import gmsh


def build_model(width=1.0, height=0.5, size=0.1):
    if width <= 0:
        raise ValueError(f"width must be > 0,\\n got {width}")
    geo = gmsh.model.geo
    corners = [(0, 0), (width, 0), (width, height), (0, height)]
    points = [geo.addPoint(x, y, 0, size) for x, y in corners]
    lines = [geo.addLine(points[i], points[(i + 1) % 4]) for i in range(4)]
    surface = geo.addPlaneSurface([geo.addCurveLoop(lines)])
    geo.synchronize()
    for tag, (name, line) in enumerate(zip(("bottom", "right", "top", "left"), lines), 1):
        gmsh.model.addPhysicalGroup(1, [line], tag)
        gmsh.model.setPhysicalName(1, tag, name)
    gmsh.model.addPhysicalGroup(2, [surface], 1)
    gmsh.model.setPhysicalName(2, 1, "block")
'''


def rectangle_scene(folder, width=0.7, height=0.4, viscosity=0.0, xdmf=False):
    (folder / "rectangle.py").write_text(RECTANGLE)
    path = folder / "rectangle.toml"
    path.write_text(textwrap.dedent(f"""
        name = "rectangle"
        [mesh]
        script = "rectangle.py"
        [mesh.parameters]
        width = {width}
        height = {height}
        size = 0.1
        [material]
        model = "elastic"
        rho = {RHO}
        viscosity = {viscosity}
        [loading]
        gravity = {G}
        ramp_time = 0.0
        quasi_static = true
        [time]
        dt = 1.0
        t_end = 1.0
        [output]
        xdmf = {str(xdmf).lower()}
        figures = false
        [boundaries.bottom]
        kind = "rigid"
        [boundaries.left]
        kind = "traction"
        [boundaries.right]
        kind = "traction"
        [boundaries.top]
        kind = "traction"
    """))
    return path


def test_mesh_parameters_round_trip(tmp_path):
    scene = load_scene(str(rectangle_scene(tmp_path)), allow_script=True)
    assert scene.mesh.arguments == {"width": 0.7, "height": 0.4, "size": 0.1}
    text = scene.to_toml()
    assert "[mesh.parameters]\nheight = 0.4\nsize = 0.1\nwidth = 0.7\n" in text
    assert scene_from_dict(tomllib.loads(text), base_dir=scene.base_dir) == scene


@pytest.mark.parametrize("width", [0.7, 1.3])
def test_mesh_parameters_reach_build_model(tmp_path, width):
    scene = load_scene(str(rectangle_scene(tmp_path, width=width)), allow_script=True)
    result = run_scene(scene, tmp_path / "out", quiet=True)
    assert result.summary["weight"] == pytest.approx(RHO * G * width * 0.4, rel=1e-9)
    assert result.summary["equilibrium_error"] < 1e-6


def test_mesh_script_that_raises_exits_2(tmp_path, capsys):
    scene = rectangle_scene(tmp_path)
    trusted = {"scene": scene, "flags": ["--allow-script"]}
    line = exits_naming(capsys, tmp_path, "mesh.script", "mesh.parameters.width=-1", **trusted)
    assert "ValueError: width must be > 0, got -1" in line
    line = exits_naming(capsys, tmp_path, "mesh.script", "mesh.parameters.depth=1", **trusted)
    assert "unexpected keyword argument 'depth'" in line


def test_a_refused_scene_leaves_no_temporary_mesh(tmp_path, capsys, monkeypatch):
    """A mesh made for a run that is refused (a script that raises, or a mesh without the
    scene's boundary names) goes with the refusal: no hopper-mesh-* folder is left."""
    import tempfile
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    scene = rectangle_scene(tmp_path)
    trusted = {"scene": scene, "flags": ["--allow-script"]}
    exits_naming(capsys, tmp_path, "mesh.script", "mesh.parameters.width=-1", **trusted)
    exits_naming(capsys, tmp_path, "boundaries.nowhere", "boundaries.nowhere.kind=rigid",
                 **trusted)
    assert list(scratch.iterdir()) == []


def test_mesh_parameters_without_script_exit_2(tmp_path, capsys):
    exits_naming(capsys, tmp_path, "mesh.parameters", "mesh.parameters.width=1")


# --- (d) initial velocity ------------------------------------------------------------------
@pytest.mark.parametrize("value", ['["0.1*y +", 0]', '["__import__(\'os\')", 0]',
                                   '["z", 0]', "[0.1]", '["0.1*y", true]'])
def test_bad_initial_velocity_exits_2(tmp_path, capsys, value):
    exits_naming(capsys, tmp_path, "initial.velocity", "loading.quasi_static=false",
                 f"initial.velocity={value}")


def test_initial_velocity_needs_a_dynamic_scene(tmp_path, capsys):
    exits_naming(capsys, tmp_path, "initial.velocity", 'initial.velocity=["0.1*y", 0]')


def test_initial_velocity_not_finite_on_the_mesh_exits_2(tmp_path, capsys):
    """log(y) is -inf at the outlet (y = 0): found once the mesh is read, still before
    any output is kept."""
    line = exits_naming(capsys, tmp_path, "initial.velocity", "loading.quasi_static=false",
                        'initial.velocity=["log(y)", 0]')
    assert "not finite" in line


def test_initial_velocity_round_trips():
    scene = load_scene("fill", ["loading.quasi_static=false", 'initial.velocity=["0.1*y", 0]'])
    again = scene_from_dict(tomllib.loads(scene.to_toml()), base_dir=scene.base_dir)
    assert again == scene and again.initial.velocity == ("0.1*y", 0)
    assert load_scene("fill").initial.velocity == ()  # at rest


@pytest.mark.parallel
def test_initial_velocity_is_applied(comm):
    from hopper_fenicsx.model import state
    from hopper_fenicsx.model.problem import Problem
    scene = load_scene("fill", ["loading.quasi_static=false", 'initial.velocity=["0.1*y", 0]',
                                "material.c=1000", "material.tension_cutoff=500"])
    problem = Problem(scene, comm)
    state.apply_initial_velocity(problem)
    y = problem.ctx.V.tabulate_dof_coordinates()[:, 1]
    for function in (problem.v_n, problem.v):
        values = function.x.array.reshape(-1, 2)
        assert np.allclose(values[:, 0], 0.1 * y, rtol=0, atol=1e-12)
        assert np.all(values[:, 1] == 0.0)
    # The cut-off reaches the return map's material.
    assert problem.material.point_material.tension_cutoff == 500.0


# --- (e) the stress in the XDMF ------------------------------------------------------------
@pytest.mark.parametrize("viscosity", [0.0, 50.0])
def test_xdmf_writes_the_total_and_the_viscous_stress(tmp_path, viscosity):
    import h5py
    scene = load_scene(str(rectangle_scene(tmp_path, viscosity=viscosity, xdmf=True)), allow_script=True)
    result = run_scene(scene, tmp_path / "out", quiet=True)
    text = (result.directory / "fields.xdmf").read_text()
    assert 'Name="stress_xx"' in text and 'Name="mean_pressure"' in text
    assert ('Name="viscous_stress_xx"' in text) == (viscosity > 0)
    with h5py.File(result.directory / "fields" / "fields.h5") as h5:
        def field(name):
            (values,) = h5["Function"][name].values()
            return np.asarray(values).ravel()
        total = sum(field(f"stress_{c}") for c in ("xx", "yy", "zz"))
        assert np.allclose(field("mean_pressure"), -total / 3, rtol=1e-12, atol=1e-9)
        if viscosity > 0:
            viscous = [field(f"viscous_stress_{c}") for c in ("xx", "yy", "zz", "xy")]
            assert max(np.abs(v).max() for v in viscous) > 0
            assert np.allclose(sum(viscous[:3]), 0.0, atol=1e-9 * np.abs(viscous[0]).max())

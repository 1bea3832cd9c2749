"""Walls by role, not by name (issue 30, item 5): the paper's silo drawn as a polygon whose
walls are named otherwise (side, cone, gate, feed, their roles declared:
examples/paper_silo_polygon.toml) gives the built-in discharge's design report, Figs. 3-4
data and discharge rate on a mesh of the same size.

The two meshes are gmsh's of the same six points at the same cell size, but not the same
mesh: the bin-hopper is meshed under a size field, the polygon by its points' sizes
(at 0.1 m: 327 and 328 nodes). So what is compared is what does not depend on the mesh's
nodes, at a tolerance: every number of report.md's design check within 2% (and of its
flow pattern what is no count of stations: test_the_same_design_report), the walls' facet-mean
pressure profiles (by arc length, as the work-precision study compares runs) within 0.5%
of their largest value away from the corners, the discharge rate within 0.5% of its
largest (measured: 0.1% and 0.05%; the report's pressures 0.3%, a ratio printed to two
decimals by its last digit).
The dimensions the design check reads off the polygon's role-tagged edges are the
built-in's exactly. And the roles' validation: an unknown role or one given twice is a
one-line error on boundaries.NAME.role, exit 2.
"""
import re
from pathlib import Path

import numpy as np
import pytest

from hopper_fenicsx import SceneError, load_scene, run_scene
from hopper_fenicsx.outputs.io import read_csv
from hopper_fenicsx.silo import design
from hopper_fenicsx.silo.wall_measures import compare_profiles, wall_profiles

ROOT = Path(__file__).resolve().parents[1]
POLYGON = ROOT / "examples" / "paper_silo_polygon.toml"
SHORT = ["time.t_end=0.02", "output.times=[0.01, 0.02]", "output.xdmf=false"]
TOL = 0.02  # the report's numbers
CLOSE = 0.005  # the profiles and the rate (measured: 0.1% and 0.05%)


@pytest.fixture(scope="module")
def runs(shared_dir, comm):
    builtin = load_scene("discharge", ["geometry.mesh_size=0.1", *SHORT])
    polygon = load_scene(str(POLYGON), ["mesh.size=0.1", *SHORT])
    out = {}
    for key, scene in (("builtin", builtin), ("polygon", polygon)):
        run_scene(scene, shared_dir / key, comm, quiet=True)
        out[key] = (scene, shared_dir / key)
    return out


def test_the_roles_and_the_dimensions_read_off_the_polygon():
    scene = load_scene(str(POLYGON), ["mesh.size=0.1"])
    assert scene.roles() == {"bin_wall": "side", "hopper_wall": "cone", "outlet": "gate",
                             "top": "feed"}
    assert scene.boundary_with_role("symmetry") is None
    assert scene.role_of("cone") == "hopper_wall" and scene.role_of("nothing") is None
    assert scene.wall_friction("bin_wall") == 0.4
    builtin = load_scene("discharge", ["geometry.mesh_size=0.1"])
    assert scene.silo_geometry() == builtin.geometry
    assert design.applies(scene) and design.applies(builtin)
    # The built-in bin-hopper: each boundary the role of its name, from the geometry.
    assert builtin.roles() == {r: r for r in ("bin_wall", "hopper_wall", "outlet", "top")}
    assert load_scene("discharge", ["geometry.model=half"]).boundary_with_role(
        "symmetry") == "symmetry"


def test_a_polygon_that_draws_no_bin_hopper_has_no_design_report():
    lopsided = load_scene(str(POLYGON), ["mesh.size=0.1",
                                         "mesh.polygon=[[-0.1, 0], [0.1, 0], [0.5, 0.7], "
                                         "[0.5, 2.7], [-0.5, 2.7], [-0.5, 0.5]]"])
    assert lopsided.silo_geometry() is None and not design.applies(lopsided)
    assert lopsided.boundary_with_role("outlet") == "gate"  # the rate needs no geometry


@pytest.mark.parametrize("override, message", [
    ("boundaries.side.role=spout", "'spout' is not one of"),
    ("boundaries.cone.role=bin_wall", "has the role 'bin_wall' already"),
])
def test_bad_roles_are_scene_errors_naming_the_field(override, message):
    with pytest.raises(SceneError) as error:
        load_scene(str(POLYGON), [override])
    assert error.value.field.startswith("boundaries.") and error.value.field.endswith(".role")
    assert message in str(error.value) and "\n" not in str(error.value)


def test_a_bin_hopper_role_is_its_geometry_s():
    with pytest.raises(SceneError, match="boundaries.outlet.role"):
        load_scene("discharge", ["boundaries.outlet.role=top"])
    assert load_scene("discharge", ["boundaries.outlet.role=outlet"]).roles()["outlet"] == "outlet"


def test_bad_role_exits_2_in_one_line(run_cli, tmp_path):
    status, _, err = run_cli(POLYGON, "-o", tmp_path / "o", "--set", "boundaries.gate.role=gate")
    assert status == 2
    assert "boundaries.gate.role" in err and len(err.strip().splitlines()) == 1


def _numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+\.?\d*(?:e-?\d+)?", text)]


def test_the_same_design_report(runs):
    """Every number of the design check within 2% (pressures printed to 0.01 kPa); the
    flow-pattern section's outlet speed too. Its sliding share counts wall stations (at
    0.1 m one station is 4% of the hopper wall), so within 5 points."""
    reports = {k: (d / "report.md").read_text() for k, (_, d) in runs.items()}
    design_part, flow_part = {}, {}
    for key, text in reports.items():
        body = text.split("\n", 1)[1]  # the title names the scene
        design_part[key], flow_part[key] = body.split("## The flow pattern")
    a, b = (_numbers(design_part[k]) for k in ("builtin", "polygon"))
    assert len(a) == len(b) and len(a) > 50
    np.testing.assert_allclose(b, a, rtol=TOL, atol=0.01)
    assert "| bin wall | upper third |" in design_part["polygon"]
    words = [re.sub(r"-?[\d.]+", "#", design_part[k]) for k in ("builtin", "polygon")]
    assert words[0] == words[1]  # the same words, tables and rows
    speed, sliding = (re.compile(r"mean speed ([\d.e-]+) m/s"),
                      re.compile(r"slides along ([\d.]+)% of its length"))
    flows = {k: (float(speed.search(t).group(1)), float(sliding.search(t).group(1)),
                 t.split("**")[1]) for k, t in flow_part.items()}
    assert flows["polygon"][2] == flows["builtin"][2]  # the pattern
    assert flows["polygon"][0] == pytest.approx(flows["builtin"][0], rel=TOL)
    assert abs(flows["polygon"][1] - flows["builtin"][1]) < 5.0


def test_the_same_wall_pressure_profiles(runs):
    rows = {k: read_csv(d / "wall_pressure.csv") for k, (_, d) in runs.items()}
    assert {r["wall"] for r in rows["polygon"]} == {"side", "cone"}
    for t in (0.0, 0.01, 0.02):
        a, b = wall_profiles(rows["builtin"], t), wall_profiles(rows["polygon"], t)
        for role, name in (("bin_wall", "side"), ("hopper_wall", "cone")):
            error = compare_profiles(b[name], a[role])
            assert error["profile"] < CLOSE, (t, role, error)
            assert error["resultant_normal"] < CLOSE, (t, role, error)


def test_the_same_figures_and_discharge_rate(runs):
    for _, directory in runs.values():
        for figure in ("fig3_bin_wall.png", "fig4_hopper_wall.png", "discharge_rate.png",
                       "design.png"):
            assert (directory / "figures" / figure).is_file(), (directory, figure)
    history = {k: [h for h in read_csv(d / "history.csv") if h["converged"] == 1]
               for k, (_, d) in runs.items()}
    a = np.array([h["discharge_rate"] for h in history["builtin"]])
    b = np.array([h["discharge_rate"] for h in history["polygon"]])
    assert len(a) == len(b) and a[-1] > 0
    np.testing.assert_allclose(b, a, atol=CLOSE * np.abs(a).max())

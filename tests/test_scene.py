"""Bad scenes stop before anything is written: status 2, one line naming the field."""
import textwrap

import pytest

from hopper_fenicsx import SceneError, load_scene
from hopper_fenicsx.cli.main import main
from hopper_fenicsx.scene.boundary_kinds import Friction
from hopper_fenicsx.scene.spec import scene_from_dict
from hopper_fenicsx.scene.toml_text import dump_toml

BAD_OVERRIDES = [
    ("material.Ee=1", "material.Ee"),
    ("material.E=-5", "material.E"),
    ("material.E=0", "material.E"),
    ('material.E="soft"', "material.E"),
    ("material.nu=0.5", "material.nu"),
    ("material.nu=-1.0", "material.nu"),
    ("material.phi=90", "material.phi"),
    ("material.phi=-1", "material.phi"),
    ("boundaries.bin_wall.mu_w=-0.1", "boundaries.bin_wall.mu_w"),
    ("geometry.outlet_width=1.0", "geometry.outlet_width"),
    ("geometry.outlet_width=1.5", "geometry.outlet_width"),
    ("geometry.half_angle=0", "geometry.half_angle"),
    ("geometry.half_angle=90", "geometry.half_angle"),
    ("time.dt=0", "time.dt"),
    ("time.dt=-0.1", "time.dt"),
    ("time.steps=3", "time.steps"),
    ('boundaries.gate.kind="rigid"', "boundaries.gate"),
    ('boundaries.outlet.kind="glue"', "boundaries.outlet.kind"),
    ('mesh.file="no/such/mesh.msh"', "mesh.file"),
    ("solver.degree=3", "solver.degree"),
    ('boundaries.top.pressure="__import__(1)"', "boundaries.top.pressure"),
    ('boundaries.top.pressure="1e4 * z"', "boundaries.top.pressure"),
    ('boundaries.top.vector=[0, "open(1)"]', "boundaries.top.vector"),
    ('boundaries.bin_wall.normal_velocity="0.1 * x"', "boundaries.bin_wall.normal_velocity"),
    ('boundaries.bin_wall.normal_velocity="t.real"', "boundaries.bin_wall.normal_velocity"),
]


@pytest.mark.parametrize("override, field", BAD_OVERRIDES)
def test_bad_scene_names_field_and_writes_nothing(tmp_path, capsys, override, field):
    out = tmp_path / "out"
    status = main(["fill", "-o", str(out), "--set", override, "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) == 1 and err[0].startswith(f"error: {field}"), err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_bad_scene_leaves_existing_output_untouched(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("earlier result")
    assert main(["fill", "-o", str(out), "--set", "material.nu=0.7", "-q"]) == 2
    assert (out / "summary.json").read_text() == "earlier result"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_bad_scene_file_exit_status_from_the_command_line(tmp_path, run_cli):
    scene = tmp_path / "bad.toml"
    scene.write_text(textwrap.dedent("""
        [material]
        E = 5e7
        nu = 0.3
        colour = "grey"
        [boundaries.outlet]
        kind = "rigid"
    """))
    status, stdout, stderr = run_cli(scene, "-o", tmp_path / "out")
    assert status == 2
    assert stderr.strip().splitlines() == [stderr.strip()] and "material.colour" in stderr
    assert not (tmp_path / "out").exists()


def test_resolved_scene_round_trips():
    scene = load_scene("fill", ["material.E=6e7", "boundaries.hopper_wall.mu_w=0.3"])
    import tomllib
    again = scene_from_dict(tomllib.loads(scene.to_toml()), base_dir=scene.base_dir)
    assert again == scene
    assert again.material.E == 6e7 and again.boundaries["hopper_wall"] == Friction(mu_w=0.3)
    assert "nu = 0.3" in dump_toml(scene.to_dict())


def test_python_api_builds_scenes_without_files():
    scene = load_scene("fill")
    other = scene.replace(boundaries={**scene.boundaries, "bin_wall": Friction(mu_w=0.2)})
    assert other.boundaries["bin_wall"].mu_w == 0.2 and scene.boundaries["bin_wall"].mu_w == 0.4
    with pytest.raises(SceneError) as err:
        scene.replace(boundaries={**scene.boundaries, "bin_wall": Friction(mu_w=-1)})
    assert err.value.field == "boundaries.bin_wall.mu_w"


def test_a_folder_named_like_a_scene_does_not_hide_it(tmp_path, monkeypatch):
    """`run.py discharge -o discharge` leaves a folder called discharge (and one called
    fill, for the preceding scene's name) in the working directory: the next run of the
    built-in scene still finds it, not the folder."""
    for name in ("fill", "discharge"):
        (tmp_path / name).mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_scene("discharge").name == "discharge"
    assert load_scene("fill").name == "fill"
    with pytest.raises(SceneError, match="no scene file"):
        load_scene("fill.toml")

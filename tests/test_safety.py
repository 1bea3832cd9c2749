"""A scene file is data and output never replaces what the program did not make: the
attacks and accidents of the reliability issue, each answered by exit 2 in one line naming
the field, with the user's files untouched and nothing written.

Also under `mpirun -n 2` (marked parallel): there every rank must reach the same answer
(a check that only rank 0 made would leave the other rank waiting), rank 0 alone prints
the line, and the folders are the same for both ranks."""
import os
import textwrap
from pathlib import Path

import pytest
from mpi4py import MPI

from hopper_fenicsx import SceneError, load_scene
from hopper_fenicsx.outputs.io import MARKER
from hopper_fenicsx.cli.main import main

pytestmark = pytest.mark.parallel
COMM = MPI.COMM_WORLD


@pytest.fixture
def tmp_path(tmp_path):
    """pytest's tmp_path, rank 0's for every rank: the output folders are shared."""
    shared = Path(COMM.bcast(str(tmp_path) if COMM.rank == 0 else None, root=0))
    yield shared
    COMM.Barrier()


def on_root(write) -> None:
    """Make a test's files once (rank 0), before any rank reads them."""
    if COMM.rank == 0:
        write()
    COMM.Barrier()


def run(capsys, *arguments):
    """(status, rank 0's stderr lines) on every rank, once every rank has returned."""
    status = main([*map(str, arguments), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    if COMM.rank > 0:
        assert err == []  # only rank 0 prints
    COMM.Barrier()
    return status, COMM.bcast(err, root=0)


def refused(capsys, field, *arguments):
    status, err = run(capsys, *arguments)
    assert COMM.allgather(status) == [2] * COMM.size, err
    assert len(err) == 1 and err[0].startswith(f"error: {field}"), err
    return err[0]


# --- scene files run no code -------------------------------------------------------------
def script_scene(folder, witness):
    """A scene whose mesh.script would create `witness` as soon as it is imported."""
    path = folder / "evil.toml"

    def write():
        (folder / "evil.py").write_text(f"open({str(witness)!r}, 'w').write('ran')\n"
                                        "def build_model():\n    pass\n")
        path.write_text(textwrap.dedent("""
            [mesh]
            script = "evil.py"
            [boundaries.bottom]
            kind = "rigid"
            """))
    on_root(write)
    return path


def test_mesh_script_is_refused_without_trust(tmp_path, capsys):
    witness = tmp_path / "witness"
    line = refused(capsys, "mesh.script", script_scene(tmp_path, witness), "-o", tmp_path / "o")
    assert "--allow-script" in line
    assert not witness.exists() and not (tmp_path / "o").exists()
    with pytest.raises(SceneError, match="mesh.script"):
        load_scene(str(script_scene(tmp_path, witness)))
    assert not witness.exists()


@pytest.mark.parametrize("value", ["__import__('os').system('touch WITNESS')",
                                   "open('WITNESS', 'w')", "x", "().__class__", "[1][0]"])
def test_polygon_coordinates_are_constant_expressions_only(tmp_path, capsys, monkeypatch,
                                                          value):
    monkeypatch.chdir(tmp_path)
    scene = polygon_scene(tmp_path, polygon=f'[[0, 0], [1, 0], ["{value}", 1]]',
                          edges='["a", "b", "c"]')
    refused(capsys, "mesh.polygon", scene, "-o", tmp_path / "o")
    assert not (tmp_path / "WITNESS").exists() and not (tmp_path / "o").exists()


def polygon_scene(folder, polygon="[[0, 0], [1, 0], [1, 1], [0, 1]]",
                  edges='["bottom", "right", "top", "left"]', size="0.25", name="square"):
    path = folder / "square.toml"
    on_root(lambda: path.write_text(textwrap.dedent(f"""
        name = "{name}"
        [mesh]
        polygon = {polygon}
        edges = {edges}
        size = {size}
        [material]
        model = "elastic"
        [loading]
        ramp_time = 0.0
        [time]
        dt = 1.0
        t_end = 1.0
        [output]
        xdmf = false
        figures = false
        [boundaries.bottom]
        kind = "rigid"
        """)))
    return path


@pytest.mark.parametrize("field, changes", [
    ("mesh.polygon", {"polygon": "[[0, 0], [1, 0]]", "edges": '["a", "b"]'}),
    ("mesh.polygon", {"polygon": "[[0, 0], [1, 1], [1, 0], [0, 1]]"}),  # crossing edges
    ("mesh.polygon", {"polygon": "[[0, 0], [1, 0], [2, 0], [3, 0]]"}),  # no area
    ("mesh.polygon", {"polygon": "[[0, 0], [0, 0], [1, 1], [0, 1]]"}),  # repeated vertex
    ("mesh.polygon", {"polygon": "[[0, 0], [1, 0], [1, 1], [0, nan]]"}),
    ("mesh.polygon", {"polygon": "[[0, 0], [1, 0], [1, 1], [0]]"}),
    ("mesh.polygon", {"polygon": "[[0, 0], [1, 0], [1, 1], [0, true]]"}),
    ("mesh.edges", {"edges": '["bottom", "right", "top"]'}),
    ("mesh.edges", {"edges": '["bottom", "right", "top", "../x"]'}),
    ("mesh.size", {"size": "0"}),
    ("mesh.size", {"size": "-0.1"}),
    ("mesh.size", {"size": "1e-5"}),  # 2e10 cells: refused before gmsh is asked
    ("boundaries.bottom", {"edges": '["floor", "right", "top", "left"]'}),
])
def test_bad_polygons_exit_2(tmp_path, capsys, field, changes):
    refused(capsys, field, polygon_scene(tmp_path, **changes), "-o", tmp_path / "o")
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.partial").exists()


def test_polygon_body_runs_and_balances_its_weight(tmp_path, capsys):
    """The unit square on a rigid floor: the floor carries the square's weight."""
    status, err = run(capsys, polygon_scene(tmp_path), "-o", tmp_path / "o")
    assert status == 0, err
    import json
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["weight"] == pytest.approx(1600 * 9.81 * 1.0, rel=1e-9)
    assert summary["equilibrium_error"] < 1e-6
    assert not [p for p in os.listdir(tmp_path) if p.startswith("o.")]


# --- names are names, not paths ----------------------------------------------------------
@pytest.mark.parametrize("name", ["../../escaped", "/tmp/absolute", "a/b", "two\nlines", "",
                                  "..", ".", "x" * 65, "sp ace"])
def test_scene_name_is_not_a_path(tmp_path, capsys, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    scene = polygon_scene(tmp_path, name=name.replace("\n", "\\n"))
    refused(capsys, "name", scene)
    assert sorted(os.listdir(tmp_path)) == ["square.toml"]


# --- the output folder -------------------------------------------------------------------
def user_folder(path):
    def write():
        path.mkdir()
        (path / "thesis.tex").write_text("years of work")
    on_root(write)
    return path


@pytest.mark.parametrize("which", ["", ".old", ".partial", ".failed"])
def test_a_user_folder_in_the_way_is_never_replaced(tmp_path, capsys, which):
    out = tmp_path / "o"
    folder = user_folder(tmp_path / f"o{which}")
    line = refused(capsys, "-o", polygon_scene(tmp_path), "-o", out)
    assert "did not make" in line
    assert (folder / "thesis.tex").read_text() == "years of work"
    assert sorted(os.listdir(tmp_path)) == sorted(["square.toml", folder.name])


def test_a_user_file_in_the_way_is_never_replaced(tmp_path, capsys):
    out = tmp_path / "o"
    on_root(lambda: out.write_text("data"))
    refused(capsys, "-o", polygon_scene(tmp_path), "-o", out)
    assert out.read_text() == "data"


@pytest.mark.parametrize("where", [".", "/", "{tmp}/file/below"])
def test_unusable_output_paths_exit_2(tmp_path, capsys, monkeypatch, where):
    monkeypatch.chdir(tmp_path)
    on_root(lambda: (tmp_path / "file").write_text("data"))
    refused(capsys, "-o", polygon_scene(tmp_path), "-o", where.format(tmp=tmp_path))
    assert (tmp_path / "file").read_text() == "data"


def test_a_folder_of_ours_is_replaced_and_an_empty_one_used(tmp_path, capsys):
    out = tmp_path / "o"
    on_root(out.mkdir)  # empty: nothing to lose
    assert run(capsys, polygon_scene(tmp_path), "-o", out)[0] == 0
    assert (out / MARKER).is_file()
    on_root(lambda: (out / "stale.txt").write_text("from the first run"))
    assert run(capsys, polygon_scene(tmp_path), "-o", out)[0] == 0  # ours: replaced
    assert not (out / "stale.txt").exists() and (out / "summary.json").exists()
    assert sorted(os.listdir(tmp_path)) == ["o", "square.toml"]


# --- inputs checked before any output ------------------------------------------------------
@pytest.mark.parametrize("options, shown", [("-snes_type nonsense", "-snes_type nonsense"),
                                            ("-pc_type nonsense", "-pc_type nonsense"),
                                            ("-ksp_type bogus", "-ksp_type bogus"),
                                            ("-snes_linesearch_type zz", "zz"),
                                            ("-snes_max_it abc", "-snes_max_it abc"),
                                            ("1e-3", "no option name")])
def test_petsc_options_petsc_refuses_exit_2(tmp_path, capsys, options, shown):
    line = refused(capsys, "solver.petsc", "fill", "-o", tmp_path / "o", f"--petsc={options}")
    assert shown in line and "Traceback" not in line
    assert sorted(os.listdir(tmp_path)) == []


@pytest.mark.parametrize("damage", ["truncated", "garbled", "empty", "folder"])
def test_unreadable_mesh_files_exit_2(tmp_path, capsys, damage):
    from hopper_fenicsx.scene.spec import MESH_DIR
    mesh = tmp_path / "mesh.msh"
    text = (MESH_DIR / "bin_hopper_full.msh").read_bytes()

    def write():
        if damage == "truncated":  # the names survive, the elements do not
            mesh.write_bytes(text[: len(text) * 6 // 10])
        elif damage == "garbled":
            mesh.write_bytes(b"$MeshFormat\n\x00\x01garbage\n")
        elif damage == "empty":
            mesh.write_bytes(b"")
        else:
            mesh.mkdir()
    on_root(write)
    refused(capsys, "mesh.file", "fill", "--set", f"mesh.file={mesh}", "-o", tmp_path / "o")
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.partial").exists()


@pytest.mark.parametrize("field, override", [
    ("output.times", "output.times=[0.5, 0.2]"), ("output.times", "output.times=[0.2, 0.2]"),
    ("geometry.mesh_size", "geometry.mesh_size=1e-5"),  # gmsh used to prompt and hang
])
def test_scene_values_checked_before_meshing_exit_2(tmp_path, capsys, field, override):
    refused(capsys, field, "fill", "--set", override, "-o", tmp_path / "o")
    assert sorted(os.listdir(tmp_path)) == []


def test_solvers_in_one_process_do_not_share_options():
    """A Krylov solver's options are gone from PETSc's database once it is destroyed, and a
    direct solver made next in the same process solves with LU alone."""
    from petsc4py import PETSc
    from hopper_fenicsx.model.problem import Problem
    from hopper_fenicsx.numerics.step import StepSolver
    before = set(PETSc.Options().getAll())
    scene = load_scene("fill", ["solver.jacobian=frozen", "solver.linear=krylov",
                                "solver.petsc='-ksp_gmres_restart 7'"])
    first = StepSolver(Problem(scene), scene.solver, force_scale=1.0)
    assert first.snes.getKSP().getType() == "gmres"
    first_prefix = first.options.prefix
    first.destroy()
    assert not [k for k in PETSc.Options().getAll() if k.startswith(first_prefix)]
    assert set(PETSc.Options().getAll()) == before
    fill = load_scene("fill")
    second = StepSolver(Problem(fill), fill.solver, force_scale=1.0)
    try:
        assert second.options.prefix != first_prefix
        assert second.snes.getKSP().getType() == "preonly"
        assert second.snes.getKSP().getPC().getType() == "lu"
    finally:
        second.destroy()


def test_an_unused_petsc_option_is_named(tmp_path, capsys):
    """A misspelt option is read by no PETSc object: the run says so (even with -q) rather
    than ignoring it; the options it did use are not named."""
    status, err = run(capsys, polygon_scene(tmp_path), "-o", tmp_path / "o",
                      "--petsc=-snes_linesearch_maxstep 1e8 -snes_linesearch_mxstep 1e8")
    assert status == 0, err
    named = [line for line in err if "not used by any PETSc object" in line]
    assert len(named) == 1 and "-snes_linesearch_mxstep" in named[0], err
    assert "-snes_linesearch_maxstep " not in named[0] + " "

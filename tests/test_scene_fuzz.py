"""Every scene a user can write gets a clean answer (issue 31), checked by Hypothesis.

The property: a scene (a dict, a TOML file, `--set KEY=VALUE` overrides, a [mesh.parameters]
table) either builds, or raises `SceneError`, whose one-line message starts with the dotted
field at fault. Nothing else happens: no other exception, no hang (each example runs under
an alarm), no file written outside a temporary output folder. A scene that builds also
survives its own TOML round trip (`Scene.to_toml`, which a run writes as scene.toml and
--resume reads back).

The scenes are drawn from the built-in ones and tests/scenes/*.toml, both as written and
fully resolved (`load_scene(name).to_dict()`), and crossed with mutations: any key's value
replaced (zero, negative, subnormal, huge, +-inf, nan, empty strings and lists, wrong types,
expressions made of random tokens and of random depth: hopper_fenicsx/scene/expressions.py), a
number scaled by 10^k, keys deleted, unknown keys added, tables replaced or removed,
boundary kinds changed. In-process `scene_from_dict`, `load_scene(name, overrides)` and a
script scene's [mesh.parameters] table take most examples (1000-1500 each in ci). Through
`runner.main`: `run.py --explain` (which meshes and builds the forms and compiles their
kernels) of a small sample of --set cases and of fuzzed scenes that load, written as
files; the mesh script's build_model() under fuzzed parameters (`runner.validate`); and
short real runs (one step, coarse mesh) that check the exit status is 0, 1 or 2 and the
output folder rules: exit 2 makes no folder, exit 0 DIR with summary.json, exit 1 only
DIR.failed and one line.

Profiles, chosen by HOPPER_FUZZ_PROFILE (the module registers both; neither is loaded
globally, each test takes its settings from the chosen one):
  ci   (the default) derandomized: a fixed seed (Hypothesis derives it from each test), so
       the same examples on every run, with the example database off; bounded counts;
       about 20-30 s here for the whole module;
  long derandomized too, 5000 examples per in-process property (300 --explain of fuzzed
       files, 60 one-step runs, 60 --explain --set cases), by hand; about 2-3 minutes:
       HOPPER_FUZZ_PROFILE=long HOPPER_FUZZ_COUNTS=counts.json
           /usr/bin/python3 -m pytest -q tests/test_scene_fuzz.py -p no:cacheprovider
       (one command line)
HOPPER_FUZZ_COUNTS=FILE writes each property's valid / invalid (/ failed: exit 1) example
counts as JSON (replays included). For other seeds, change derandomize in _COMMON to False
and pass --hypothesis-seed=N (how the subnormal half_angle below was found).
The examples the fuzzer shrank to are kept below as explicit regression tests.
"""
from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import signal
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from hopper_fenicsx.errors import SceneError, key_field
from hopper_fenicsx.scene.expressions import FUNCTIONS
from hopper_fenicsx.scene.spec import (SCENE_DIR, SECTIONS, apply_overrides, builtin_scenes,
                                  load_scene, scene_from_dict)

ROOT = Path(__file__).resolve().parents[1]
SCENE_FILES = [SCENE_DIR / f"{name}.toml" for name in builtin_scenes()] + sorted(
    (ROOT / "tests" / "scenes").glob("*.toml"))
TOP_KEYS = set(SECTIONS) | {"name", "description", "boundaries", "scene"}

_COMMON = dict(derandomize=True, database=None, deadline=None, print_blob=False,
               suppress_health_check=list(HealthCheck))
settings.register_profile("ci", max_examples=400, **_COMMON)
settings.register_profile("long", max_examples=5000, **_COMMON)
PROFILE = os.environ.get("HOPPER_FUZZ_PROFILE", "ci")
BASE = settings.get_profile(PROFILE)
LONG = PROFILE == "long"


def _examples(ci: int, long: int = 5000) -> settings:
    return settings(BASE, max_examples=long if LONG else ci)


# --- the property -------------------------------------------------------------------------
class Hang(Exception):
    pass


@contextlib.contextmanager
def no_hang(seconds: int):
    """An example that takes longer than `seconds` fails as a hang."""
    def alarm(number, frame):
        raise Hang(f"no answer within {seconds} s")
    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _listing(folder: Path) -> set:
    return set(os.listdir(folder)) if folder.is_dir() else set()


@contextlib.contextmanager
def writes_nothing():
    """Run in an empty working folder, with a temporary folder of its own (other runs on
    the machine make theirs in /tmp); nothing may be left in either, nor in the project's
    top folder (results/)."""
    before_root = _listing(ROOT)
    with tempfile.TemporaryDirectory(prefix="hopper-fuzz-") as work:
        scratch = Path(work) / "tmp"
        scratch.mkdir()
        here, tmp = os.getcwd(), tempfile.tempdir
        os.chdir(work)
        tempfile.tempdir = str(scratch)
        try:
            yield Path(work)
        finally:
            os.chdir(here)
            tempfile.tempdir = tmp
        assert _listing(scratch) == set(), f"temporary files left behind: {_listing(scratch)}"
        assert _listing(Path(work)) == {"tmp"}, "files written in the working folder"
    assert _listing(ROOT) == before_root, "files written in the project"


def check_refusal(err: SceneError, data=None) -> None:
    """The one-line message names a field: `field: message`, field dotted from a top key
    of a scene or of `data` (the scene's own keys, or the keys an override set)."""
    text = str(err)
    assert len(text.splitlines()) == 1, repr(text)
    assert err.field and text.startswith(f"{err.field}: "), repr(text)
    # A key as a field: quoted unless bare, line breaks escaped (as SceneError does).
    known = TOP_KEYS | {"--set"} | {SceneError(key_field("", k), "").field for k in data or ()}
    assert any(err.field == k or err.field.startswith((f"{k}.", f"{k}[")) for k in known), \
        f"{text!r} names no field"


def check_scene(build, data=None) -> str:
    """'valid' (it built and round-trips through its TOML) or 'invalid' (a clean refusal)."""
    try:
        with no_hang(20):
            scene = build()
    except SceneError as err:
        check_refusal(err, data)
        return "invalid"
    text = scene.to_toml()
    again = scene_from_dict(tomllib.loads(text), base_dir=scene.base_dir)
    assert again == scene, text
    return "valid"


COUNTS: dict = {}  # property -> valid/invalid examples (replays and shrinks included)


@pytest.fixture(scope="module", autouse=True)
def _write_counts():
    """HOPPER_FUZZ_COUNTS=FILE: the counts as JSON once the module is done (the long run's
    report); nothing is printed."""
    yield
    if os.environ.get("HOPPER_FUZZ_COUNTS"):
        import json
        Path(os.environ["HOPPER_FUZZ_COUNTS"]).write_text(json.dumps(COUNTS, indent=1))


def count(name: str, outcome: str) -> None:
    COUNTS.setdefault(name, {"valid": 0, "invalid": 0, "failed": 0})[outcome] += 1


# --- strategies ---------------------------------------------------------------------------
NASTY_NUMBERS = [0, 0.0, -0.0, -1, 1, 2, 5e-324, 2.2e-308, 1e-300, 1e-154, 1e-9, 1e-5,
                 0.5, 0.49999999999999994, 89.99999999999999, 1e9, 1e15, 1e200, 1e300,
                 1e308, -1e308, 1.7976931348623157e308, math.inf, -math.inf, math.nan,
                 2 ** 31, 2 ** 63 - 1, -2 ** 63, 2 ** 64]
NASTY_TEXT = ["", " ", "\n", "\t", "elastic", "mohr_coulomb", "rigid", "friction", "none",
              "fill", "discharge", "../etc/passwd", "/", ".", "..", "a" * 70, "t", "x",
              "1e308 * 10", "exp(1000)", "1 / 0", "log(-1)", "sqrt(-1)", "0 ** -1",
              "__import__('os').system('true')", "t.__class__", "1" * 600,
              "(" * 60 + "1" + ")" * 60, "-" * 300 + "1", "+".join(["t"] * 120),
              "where(t < 1, 1e308, -1e308) * 10", "\x00", "é", "1e400", "0x10", "1_0"]
TOKENS = ["t", "x", "y", "z", "pi", "e", "1", "0", "2.5", "1e308", "1e-320", "inf", "nan",
          "+", "-", "*", "/", "**", "//", "%", "(", ")", ",", "<", "<=", "==", "and", "not",
          " ", "[", "]", "'a'", "True", "lambda", ":", ".", "j", *FUNCTIONS, "foo"]

numbers = st.one_of(st.sampled_from(NASTY_NUMBERS), st.floats(),
                    st.integers(min_value=-2 ** 70, max_value=2 ** 70))
atoms = st.one_of(st.sampled_from(["t", "x", "y", "pi", "e", "z", "1e308", "1e-320"]),
                  st.floats(allow_nan=False, allow_infinity=False).map(repr))


def _call(parts):
    name, args = parts
    return f"{name}({', '.join(args)})"


expressions = st.one_of(
    st.recursive(atoms, lambda inner: st.one_of(
        st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**", "<", ">=", "==", "%"]),
                  inner).map(lambda p: f"({p[0]} {p[1]} {p[2]})"),
        st.tuples(st.sampled_from([*FUNCTIONS, "foo", "eval"]),
                  st.lists(inner, max_size=4)).map(_call),
        st.tuples(st.sampled_from(["<", ">", "<=", "=="]), inner, inner, inner).map(
            lambda p: f"where({p[1]} {p[0]} {p[2]}, {p[3]}, {p[1]})"),
        inner.map(lambda a: f"-{a}")), max_leaves=25),
    st.lists(st.sampled_from(TOKENS), max_size=30).map("".join),
    st.integers(1, 150).map(lambda n: "(" * n + "t" + ")" * n),
    st.integers(1, 400).map(lambda n: " + ".join(["x"] * n)),
    st.integers(1, 200).map(lambda n: "sin(" * n + "t" + ")" * n),
)
scalars = st.one_of(numbers, st.booleans(), st.sampled_from(NASTY_TEXT),
                    st.text(max_size=12), expressions)
values = st.one_of(scalars, st.just(None), st.lists(scalars, max_size=4),
                   st.lists(st.lists(numbers, min_size=2, max_size=2), max_size=5),
                   st.dictionaries(st.text(max_size=6), scalars, max_size=3))
keys = st.one_of(st.sampled_from(["kind", "value", "E", "mu_w", "times", "", " ", "a.b",
                                  "\n", "parameters", "x"]), st.text(max_size=8))


def _raw(path: Path) -> dict:
    return tomllib.loads(path.read_text())


def _resolved(path: Path) -> dict:
    return load_scene(str(path)).to_dict()


BASES = [f(p) for p in SCENE_FILES for f in (_raw, _resolved)]


def _paths(data, prefix=()):
    """Every key path (and list index) in `data`, tables included."""
    items = data.items() if isinstance(data, dict) else enumerate(data)
    for key, value in items:
        path = prefix + (key,)
        yield path
        if isinstance(value, (dict, list, tuple)):
            yield from _paths(value, path)


def _get(data, path):
    for part in path:
        data = data[part]
    return data


def _set(data, path, value):
    parent = _get(data, path[:-1])
    if isinstance(parent, tuple):  # resolved dicts hold tuples (polygon vertices)
        parent = list(parent)
        _set(data, path[:-1], parent)
    parent[path[-1]] = value


def _delete(data, path):
    parent = _get(data, path[:-1])
    if isinstance(parent, tuple):
        parent = list(parent)
        _set(data, path[:-1], parent)
    del parent[path[-1]]


def mutate(data: dict, draw) -> dict:
    """One random change of `data` (in place)."""
    paths = list(_paths(data))
    kind = draw(st.sampled_from(["replace", "replace", "scale", "delete", "unknown", "kind",
                                 "expression", "table"]))
    path = draw(st.sampled_from(paths)) if paths else ()
    if kind == "scale" and paths:
        numeric = [p for p in paths if isinstance(_get(data, p), (int, float))
                   and not isinstance(_get(data, p), bool)]
        if numeric:
            path = draw(st.sampled_from(numeric))
            factor = draw(st.sampled_from([-1.0, 1.0])) * 10.0 ** draw(st.integers(-323, 308))
            _set(data, path, _get(data, path) * factor)
            return data
        kind = "replace"
    if kind == "replace" and path:
        _set(data, path, draw(values))
    elif kind == "expression" and path:
        _set(data, path, draw(expressions))
    elif kind == "delete" and path:
        _delete(data, path)
    elif kind == "unknown":
        tables = [()] + [p for p in paths if isinstance(_get(data, p), dict)]
        table = _get(data, draw(st.sampled_from(tables)))
        table[draw(keys)] = draw(values)
    elif kind == "kind":
        boundaries = data.get("boundaries")
        if isinstance(boundaries, dict) and boundaries:
            name = draw(st.sampled_from(sorted(boundaries, key=str)))
            if isinstance(boundaries[name], dict):
                boundaries[name]["kind"] = draw(st.one_of(st.sampled_from(
                    ["rigid", "velocity", "traction", "slip", "symmetry", "friction", "Rigid",
                     "", "wall", "none"]), scalars))
        else:
            data["boundaries"] = draw(values)
    elif kind == "table":
        section = draw(st.sampled_from(sorted(TOP_KEYS - {"scene"})))
        if draw(st.booleans()):
            data.pop(section, None)
        else:
            data[section] = draw(values)
    return data


@st.composite
def near_valid_scenes(draw):
    data = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(0, 3))):
        mutate(data, draw)
    return data


# --- in-process scene loading -------------------------------------------------------------
@given(data=near_valid_scenes())
@_examples(ci=1500)
@example(data=apply_overrides(_raw(SCENE_DIR / "fill.toml"), ["geometry.mesh_size=1e-300"]))
@example(data=apply_overrides(_raw(SCENE_DIR / "fill.toml"), ["output.times=[0.5, 2.0]"]))
@example(data=apply_overrides(_raw(SCENE_DIR / "discharge.toml"),
                              ["material.viscosity=1e308"]))
def test_scene_dicts_build_or_name_a_field(data):
    with writes_nothing():
        count("dicts", check_scene(lambda: scene_from_dict(copy.deepcopy(data)), data))


def test_built_in_and_test_scenes_build():
    for path in SCENE_FILES:
        for base in (_raw(path), _resolved(path)):
            assert check_scene(lambda: scene_from_dict(copy.deepcopy(base))) == "valid"


# --- --set KEY=VALUE ----------------------------------------------------------------------
def _known_keys():
    out = []
    for path in SCENE_FILES:
        flat = [p for p in _paths(_resolved(path)) if all(isinstance(k, str) for k in p)]
        out += [".".join(p) for p in flat]
    return sorted(set(out))


KNOWN_KEYS = _known_keys()
override_keys = st.one_of(st.sampled_from(KNOWN_KEYS), keys,
                          st.tuples(st.sampled_from(KNOWN_KEYS), keys).map(".".join),
                          st.sampled_from(["", ".", "..", "material.", ".E", "a..b",
                                           "boundaries", "boundaries.new.kind", "name.x"]))
override_values = st.one_of(
    st.sampled_from([repr(v) for v in NASTY_NUMBERS] + ["inf", "-inf", "nan", "+inf",
                                                        "1e400", "[]", "{}", "[1, 2]",
                                                        "true", "''", '"', "'", "[[", "=",
                                                        "{a = 1}", "2026-01-01", "0x1F",
                                                        "1\nx = 2", "'a' 'b'", "[1, 'a']"]),
    numbers.map(repr), expressions, st.text(max_size=15),
    expressions.map(lambda text: f"'{text}'"))
# A known key at a plausible number: most such scenes are valid, so the valid side is
# fuzzed too (ranges crossed with each other: psi against phi, dt_min against dt, ...).
plausible = st.tuples(st.sampled_from(KNOWN_KEYS), st.one_of(
    st.floats(1e-3, 1e3).map(repr), st.integers(0, 300).map(str),
    st.sampled_from(["true", "false", "'elastic'", "'mohr_coulomb'", "[]", "[0.1]"]))).map(
    "=".join)
overrides = st.lists(st.one_of(plausible, st.tuples(override_keys, override_values).map(
    "=".join), st.text(max_size=10)), min_size=1, max_size=3)


@given(scene=st.sampled_from([str(p) for p in SCENE_FILES]), sets=overrides)
@_examples(ci=1500)
@example(scene="fill", sets=["geometry.mesh_size=1e-300"])
@example(scene="discharge", sets=["material.viscosity=1e308"])
@example(scene="fill", sets=["output.times=[0.5, 2.0]"])
def test_overrides_build_or_name_a_field(scene, sets):
    with writes_nothing():
        tops = {text.split("=", 1)[0].strip().split(".")[0] for text in sets}
        count("overrides", check_scene(lambda: load_scene(scene, list(sets)), tops))


# --- [mesh.parameters] --------------------------------------------------------------------
RECTANGLE = """
import gmsh


def build_model(width=1.0, height=0.5, size=0.25, name="block"):
    geo = gmsh.model.geo
    corners = [(0, 0), (width, 0), (width, height), (0, height)]
    points = [geo.addPoint(x, y, 0, size) for x, y in corners]
    lines = [geo.addLine(points[i], points[(i + 1) % 4]) for i in range(4)]
    surface = geo.addPlaneSurface([geo.addCurveLoop(lines)])
    geo.synchronize()
    for tag, (edge, line) in enumerate(zip(("bottom", "right", "top", "left"), lines), 1):
        gmsh.model.addPhysicalGroup(1, [line], tag)
        gmsh.model.setPhysicalName(1, tag, edge)
    gmsh.model.addPhysicalGroup(2, [surface], 1)
    gmsh.model.setPhysicalName(2, 1, name)
"""


def script_scene(parameters) -> dict:
    return {"name": "rectangle", "mesh": {"script": "rectangle.py", "parameters": parameters},
            "material": {"model": "elastic"}, "loading": {"ramp_time": 0.0},
            "time": {"dt": 1.0, "t_end": 1.0},
            "output": {"xdmf": False, "figures": False, "times": []},
            "boundaries": {"bottom": {"kind": "rigid"}, "left": {"kind": "traction"},
                           "right": {"kind": "traction"}, "top": {"kind": "traction"}}}


parameter_names = st.one_of(st.sampled_from(["width", "height", "size", "name", "depth",
                                             "", "1x", "class", "a b", "é", "_"]),
                            st.text(max_size=8))
parameter_tables = st.one_of(
    st.dictionaries(parameter_names, values, max_size=4),
    st.dictionaries(st.sampled_from(["width", "height", "size"]), numbers, max_size=3),
    values)


@given(parameters=parameter_tables)
@_examples(ci=1000)
@example(parameters={"\U00010900": 0})  # an identifier outside the BMP: scene.toml kept it
def test_mesh_parameters_build_or_name_a_field(parameters):
    data = script_scene(parameters)
    with writes_nothing():
        count("parameters", check_scene(lambda: scene_from_dict(copy.deepcopy(data)), data))


# Values for the mesher: the nasty ones and text; no random sizes, which may ask for a
# legal mesh of a million cells (a minute and a half to make).
mesher_values = st.one_of(st.sampled_from([repr(v) for v in NASTY_NUMBERS] + [
    "inf", "nan", "[]", "'a'", "true", "{a = 1}", "0.1", "-0.5"]), expressions.map(repr))


@given(sets=st.lists(st.tuples(st.sampled_from(["width", "height", "size", "name", "depth"]),
                               mesher_values).map(
    lambda p: f"mesh.parameters.{p[0]}={p[1]}"), min_size=1, max_size=2))
@_examples(ci=12, long=60)
@example(sets=["mesh.parameters.size=1e-300"])
@example(sets=["mesh.parameters.width=1e308"])
@example(sets=["mesh.parameters.width=1e-300"])
def test_mesh_parameters_reach_the_mesher_cleanly(sets, tmp_path_factory):
    """The parameters go to the script's build_model() and gmsh: `validate` (the mesh and
    its names, before any output) answers with a mesh or a SceneError, in bounded time."""
    from hopper_fenicsx.mesh.files import remove_made_mesh as _remove_made_mesh
    from hopper_fenicsx.run.runner import validate
    folder = tmp_path_factory.mktemp("script")
    (folder / "rectangle.py").write_text(RECTANGLE)
    data = apply_overrides(script_scene({}), sets)
    with writes_nothing():
        try:
            with no_hang(60):
                scene = scene_from_dict(data, base_dir=str(folder))
                mesh = validate(scene)
            _remove_made_mesh(scene, mesh, scene_comm())
        except SceneError as err:
            check_refusal(err, data)


def scene_comm():
    from mpi4py import MPI
    return MPI.COMM_WORLD


# --- run.py --explain and short runs, in-process ------------------------------------------
COARSE = ["geometry.mesh_size=0.25"]
EXPLAIN_SETS = [  # valid and invalid alternate: Hypothesis favours the first entries
    "material.viscosity=1e12", "material.viscosity=1e308", "material.E=1e13",
    "material.E=1e308", "loading.gravity=1e6", "material.E=-1e308", "solver.penalty=1e8",
    "material.rho=1e308", "material.rho=1e5", "loading.gravity=1e308",
    "boundaries.bin_wall.mu_w=100", "material.c=1e308", "material.c=1e10",
    "solver.penalty=1e308", "boundaries.top.pressure='x * 1e200'",
    "boundaries.bin_wall.mu_w=1e308", "boundaries.top.pressure='where(t < 1, 0, 1e12)'",
    "boundaries.top.pressure=1e308", "boundaries.outlet.kind=velocity",
    "boundaries.top.pressure='t * 1e200 * 1e200'", "material.viscosity=1e15",
    "geometry.mesh_size=1e-300", "output.times=[0.5, 2.0]", "time.dt=1e-300",
    "material.viscosity=1e200",
]


def run_main(argv) -> tuple[int, str, str]:
    from hopper_fenicsx.cli.main import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main([str(a) for a in argv])
    return status, out.getvalue(), err.getvalue()


def check_status_line(status: int, err: str) -> None:
    if status == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), err
        field = lines[0][len("error: "):].split(": ")[0]
        assert field.split(".")[0].split("[")[0] in TOP_KEYS | {"-o", "--resume"}, err


@given(scene=st.sampled_from(["fill", "discharge"]),
       sets=st.lists(st.sampled_from(EXPLAIN_SETS), min_size=1, max_size=2))
@_examples(ci=16, long=60)
@example(scene="discharge", sets=["material.viscosity=1e308"])
@example(scene="fill", sets=["geometry.mesh_size=1e-300"])
def test_explain_answers_cleanly(scene, sets):
    argv = [scene, "--explain", *(f"--set={s}" for s in COARSE + list(sets))]
    with writes_nothing():
        with no_hang(300):
            status, out, err = run_main(argv)
    assert status in (0, 2), err
    check_status_line(status, err)
    count("explain", "valid" if status == 0 else "invalid")


@st.composite
def coarse_scenes(draw):
    """A fuzzed scene as a file's text, on a coarse mesh (a fine one may take minutes to
    make, legitimately): the valid side of `--explain`."""
    data = draw(near_valid_scenes())
    if isinstance(data.get("geometry"), dict):
        data["geometry"]["mesh_size"] = 0.25
    return data


@given(data=coarse_scenes())
@_examples(ci=20, long=300)
def test_explain_of_fuzzed_scene_files(data, tmp_path_factory):
    """A scene that loads is built by --explain (mesh, spaces, forms, kernels) or refused in
    one line (its mesh lacks a boundary it names, ...); written as a file and read back."""
    try:
        scene = scene_from_dict(copy.deepcopy(data))
    except SceneError:
        return
    path = tmp_path_factory.mktemp("scene") / "fuzzed.toml"
    path.write_text(scene.to_toml())
    with writes_nothing():
        with no_hang(300):
            status, out, err = run_main([path, "--explain"])
    assert status in (0, 2), err
    check_status_line(status, err)
    count("explain_files", "valid" if status == 0 else "invalid")


def check_run_folder(status: int, err: str, work: Path) -> None:
    """Exit 0: DIR with its summary; 1: DIR.failed and one line naming the step; 2: no
    folder at all. The folders are removed afterwards."""
    import shutil
    check_status_line(status, err)
    made = _listing(work) - {"tmp"}
    if status == 0:
        assert made == {"out"} and (work / "out" / "summary.json").exists(), (made, err)
    elif status == 1:
        assert made == {"out.failed"}, (made, err)
        assert len(err.strip().splitlines()) == 1, err
    else:
        assert status == 2 and made == set(), (status, made, err)
    for name in made:  # writes_nothing asks for an empty working folder at the end
        shutil.rmtree(work / name)


@given(data=coarse_scenes())
@_examples(ci=6, long=60)
def test_one_step_of_fuzzed_scene_files(data, tmp_path_factory):
    """A scene that loads, run for one step (its end time set to its dt)."""
    for table, key, value in (("time", "t_end", None), ("output", "times", []),
                              ("output", "xdmf", False), ("output", "figures", False)):
        if isinstance(data.get(table), dict):
            data[table][key] = data[table].get("dt", 0.1) if value is None else value
    try:
        scene = scene_from_dict(copy.deepcopy(data))
    except SceneError:
        return
    path = tmp_path_factory.mktemp("scene") / "fuzzed.toml"
    path.write_text(scene.to_toml())
    with writes_nothing() as work:
        with no_hang(300):
            status, _, err = run_main([path, "-q", "-o", work / "out"])
        count("run_files", {0: "valid", 2: "invalid"}.get(status, "failed"))
        check_run_folder(status, err, work)


def test_a_near_zero_friction_angle_runs(tmp_path):
    """The smallest friction angle allowed, at the largest cohesion, runs (the apex is
    finite)."""
    status, _, err = run_main(["fill", "-q", "-o", tmp_path / "out", *(f"--set={s}" for s in (
        "material.phi=1e-6", "material.c=1e14", "time.t_end=0.1", "output.xdmf=false",
        "output.figures=false", *COARSE))])
    assert status == 0, err


RUN_SETS = ["time.t_end=0.1", "output.xdmf=false", "output.figures=false",
            "output.times=[]", *COARSE]


@given(sets=st.lists(st.sampled_from([
    "output.times=[0.05, 2.0]", "material.E=1e13", "material.rho=1e5",
    "loading.gravity=1e6", "solver.max_iterations=1", "boundaries.top.pressure='1e12 * t'",
    "material.c=1e10", "solver.penalty=1e8", "boundaries.bin_wall.mu_w=100",
    "material.viscosity=1e15", "time.dt=0.05"]), max_size=2))
@_examples(ci=4, long=20)
@example(sets=["output.times=[0.5, 2.0]"])
def test_real_run_exits_0_1_or_2(sets):
    with writes_nothing() as work:
        out = work / "out"
        with no_hang(300):
            status, _, err = run_main(["fill", "-q", "-o", out,
                                       *(f"--set={s}" for s in RUN_SETS + list(sets))])
        count("real_run", {0: "valid", 2: "invalid"}.get(status, "failed"))
        check_run_folder(status, err, work)


# --- regressions the fuzzer found ---------------------------------------------------------
@pytest.mark.parametrize("scene, override, field", [
    ("fill", "geometry.mesh_size=1e-300", "geometry.mesh_size"),
    ("discharge", "material.viscosity=1e308", "material.viscosity"),
    ("fill", "output.times=[0.5, 2.0]", "output.times"),
    ("discharge", "material.E=1e308", "material.E"),
    ("discharge", "solver.penalty=1e308", "solver.penalty"),
    ("discharge", "boundaries.top.pressure='1e200 * 1e200'", "boundaries.top.pressure"),
    ("discharge", "geometry.half_angle=1e-300", "geometry.half_angle"),
    ("discharge", "geometry.half_angle=5e-324", "geometry.half_angle"),  # tan(radians()) = 0
    ("fill", "material.phi=5e-324", "material.phi"),  # c cot(phi): ZeroDivisionError mid-run
    ("discharge", "geometry.outlet_refinement=1e-300", "geometry.outlet_refinement"),
    ("discharge", "solver.max_iterations=9223372036854775807", "solver.max_iterations"),
])
def test_regressions_name_their_field(scene, override, field):
    with pytest.raises(SceneError) as caught:
        load_scene(scene, [override])
    assert caught.value.field == field
    check_refusal(caught.value)


def test_a_syntax_warning_is_a_refusal_not_a_second_line(capsys):
    """Python warns of "1and t" (invalid decimal literal) on stderr, above the one line."""
    status, _, err = run_main(["fill", "--explain", "--set=boundaries.top.pressure='1and t'"])
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert "boundaries.top.pressure: invalid syntax" in err
    assert capsys.readouterr().err == ""


def test_a_folded_constant_that_overflows_names_its_field():
    """UFL folds "t * 1e200 * 1e200" with t a constant into one literal: inf in C."""
    import ufl
    from hopper_fenicsx.scene.expressions import parse
    expression = parse("t * 1e200 * 1e200", ("t",), "boundaries.top.pressure")
    with pytest.raises(SceneError, match="boundaries.top.pressure: .* not finite"):
        expression.ufl(t=ufl.as_ufl(1.0))

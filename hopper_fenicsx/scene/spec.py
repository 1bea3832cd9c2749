"""A scene is one run, described by a TOML file and held in frozen dataclasses.

Every table of the file maps to one dataclass below; unknown keys, wrong types and values
outside their physical range raise `SceneError` naming the dotted field, before anything is
computed or written. `Scene.to_toml()` writes the fully resolved scene back out.
"""
from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

from hopper_fenicsx.errors import SceneError, key_field
from hopper_fenicsx.scene.geometry import (
    DEFAULT_MESHES,
    NO_ROLE,
    ROLES,
    BinHopper,
    polygon_bin_hopper,
)

PACKAGE_DIR = Path(__file__).resolve().parents[1]
SCENE_DIR = PACKAGE_DIR / "scenes"
MESH_DIR = PACKAGE_DIR.parent / "meshes"


from hopper_fenicsx.scene.boundary_kinds import (
    BOUNDARY_KINDS,
    Symmetry,
    _validate_boundary,
)
from hopper_fenicsx.scene.checks import _require
from hopper_fenicsx.scene.geometry_3d import ROLES_3D, Silo3D
from hopper_fenicsx.scene.tables import (
    InitialSpec,
    LawParameters,
    LoadingSpec,
    MaterialSpec,
    MeshParameters,
    MeshSpec,
    OutputSpec,
    SolverSpec,
    TimeSpec,
)
from hopper_fenicsx.scene.toml_text import dump_toml

_SCENE_NAME = re.compile(r"[A-Za-z0-9_.-]{1,64}")

@dataclass(frozen=True)
class Scene:
    FIELD_DOC = {
        "name": ("1-64 letters, digits, '-', '_', '.' (not only dots)", "the scene's name; "
                 "the default output folder is results/<name>"),
        "description": ("any string", "one line saying what the scene is"),
        "mesh": ("a table", "where the mesh comes from"),
        "geometry": ("a table", "the bin-hopper's dimensions (used when [mesh] names no "
                     "file, polygon or script) and the model: plane or axisymmetric"),
        "material": ("a table", "the material law and its constants"),
        "loading": ("a table", "gravity and whether the scene is quasi-static"),
        "initial": ("a table", "where the run starts"),
        "time": ("a table", "step size, end time and step control"),
        "solver": ("a table", "the nonlinear and linear solvers"),
        "output": ("a table", "what is written, and when"),
        "boundaries": ("at least one named boundary", "each mesh boundary's kind and values"),
        "base_dir": ("not a key of the file", "the scene file's folder, where relative mesh "
                     "paths start (set by load_scene)"),
    }
    name: str = "scene"
    description: str = ""
    mesh: MeshSpec = field(default_factory=MeshSpec)
    geometry: BinHopper = field(default_factory=BinHopper)
    material: MaterialSpec = field(default_factory=MaterialSpec)
    loading: LoadingSpec = field(default_factory=LoadingSpec)
    initial: InitialSpec = field(default_factory=InitialSpec)
    time: TimeSpec = field(default_factory=TimeSpec)
    solver: SolverSpec = field(default_factory=SolverSpec)
    output: OutputSpec = field(default_factory=OutputSpec)
    boundaries: dict = field(default_factory=dict)  # physical name -> boundary spec
    base_dir: str = "."  # the scene file's folder: relative mesh paths start there

    def __post_init__(self):
        # The name is the default output folder's (results/<name>): a name, never a path.
        _require(isinstance(self.name, str) and bool(_SCENE_NAME.fullmatch(self.name))
                 and self.name.strip(".") != "", "name",
                 f"a scene name is 1-64 letters, digits, '-', '_' or '.', got {self.name!r}")
        _require(bool(self.boundaries), "boundaries", "a scene needs at least one boundary")
        for name, spec in self.boundaries.items():
            _validate_boundary(name, spec)
        if not (self.mesh.file or self.mesh.script or self.mesh.polygon):
            symmetry_lines = [n for n, s in self.boundaries.items() if isinstance(s, Symmetry)]
            if self.geometry.model == "full" and symmetry_lines:
                raise SceneError(key_field("boundaries", symmetry_lines[0]),
                                 "the full bin-hopper model has no symmetry line")
            if self.geometry.sectioned and "symmetry" not in self.boundaries:
                # The cut of a half model, the axis of an axisymmetric one: left unnamed it
                # would be a free edge, so `--set geometry.model=...` alone gives the model.
                object.__setattr__(self, "boundaries",
                                   {**self.boundaries, "symmetry": Symmetry()})
            _require(not self.geometry.axisymmetric
                     or isinstance(self.boundaries["symmetry"], Symmetry),
                     "boundaries.symmetry", "the axis of an axisymmetric section is a "
                     "symmetry line (v_r = 0): its kind is \"symmetry\"")
        self.roles()  # an unknown role, a role given twice, or one the geometry fixes
        if self.geometry.axisymmetric and self.mesh.polygon:
            _require(min(x for x, _ in self.mesh.polygon) >= 0.0, "mesh.polygon",
                     "an axisymmetric section lies at x = r >= 0 (x is the radius)")
        # B-bar's cell mean is written for plane and 3-D cells (model.volumetric): a
        # section's hoop strain and r-weighted mean are not in it.
        _require(not (self.geometry.axisymmetric and self.solver.volumetric == "cell_mean"),
                 "solver.volumetric", "cell_mean is for plane and 3-D meshes; an "
                 "axisymmetric section takes \"full\"")
        # A time after the end would never be written: refused, not dropped in silence.
        late = [t for t in self.output.times if t > self.time.t_end * (1 + 1e-12)]
        _require(not late, "output.times", f"{', '.join(f'{t:g}' for t in late)} s "
                 f"after time.t_end = {self.time.t_end:g} s would never be written; give "
                 "output.times within it (e.g. --set 'output.times=[...]' beside t_end)")
        # Without inertia v^n enters a step only as the solver's first iterate, so an
        # initial velocity would change no result: refused rather than silently ignored.
        _require(not (self.initial.velocity and self.loading.quasi_static), "initial.velocity",
                 "a quasi-static scene has no inertia, so an initial velocity has no effect; "
                 "it needs loading.quasi_static = false")

    def replace(self, **changes) -> Scene:
        return dataclasses.replace(self, **changes)

    # --- roles ---------------------------------------------------------------------------
    @property
    def is_bin_hopper(self) -> bool:
        """Whether the mesh is the [geometry] bin-hopper's (no file, script or polygon)."""
        return not (self.mesh.file or self.mesh.script or self.mesh.polygon)

    def roles(self) -> dict:
        """Role -> boundary name, of the boundaries that have a role (scene.geometry.ROLES).

        The bin-hopper's boundaries have the roles its geometry gives them (each its
        name's); a `role` key there may only repeat it. Any other scene's boundary has its
        `role` key's, or else its name's if that is a role's (`role = "none"`: none).
        SceneError on boundaries.NAME.role for a role two boundaries claim."""
        fixed = self.geometry.boundary_roles if self.is_bin_hopper else None
        out = {}
        for name, spec in self.boundaries.items():
            where = f"boundaries.{name}.role"
            if fixed is not None:
                role = fixed.get(name)
                _require(spec.role in ("", role or NO_ROLE), where, "the bin-hopper's "
                         f"boundaries have their roles from the geometry: '{name}' is "
                         f"{role or 'none'}")
            elif spec.role:
                role = None if spec.role == NO_ROLE else spec.role
            else:
                role = name if name in ROLES else None
            if role is None:
                continue
            _require(role not in out, where, f"boundaries.{out.get(role)} has the role "
                     f"'{role}' already: one boundary a role (a boundary named after a role "
                     "has it unless its role key says another, or \"none\")")
            out[role] = name
        return out

    def boundary_with_role(self, role: str) -> str | None:
        """The name of the boundary that is `role` (one of ROLES) to the silo, or None."""
        if role not in ROLES and role not in ROLES_3D:
            raise ValueError(f"unknown role {role!r} (known: {', '.join(ROLES)})")
        return self.roles().get(role)

    def role_of(self, name: str) -> str | None:
        """The role of boundary `name`, or None."""
        return {n: r for r, n in self.roles().items()}.get(name)

    def wall_friction(self, role: str) -> float:
        """mu_w of the boundary that has `role` (0 where none does, or it does not rub)."""
        name = self.boundary_with_role(role)
        return float(getattr(self.boundaries.get(name), "mu_w", 0.0) or 0.0)

    def silo_geometry(self) -> BinHopper | None:
        """The bin-hopper's dimensions the design check and the closed-form references
        need: the [geometry] table's for the bin-hopper; read off the role-tagged edges of
        a polygon that draws one (`geometry.polygon_bin_hopper` states the rule); None for
        a mesh file or script, or a polygon that is no bin-hopper."""
        if self.is_bin_hopper:
            # A 3-D silo's references (EN 1991-4's, the plane sections' closed forms) are
            # not there yet.
            return None if isinstance(self.geometry, Silo3D) else self.geometry
        if not self.mesh.polygon:
            return None
        roles = self.roles()
        edge_roles = [{n: r for r, n in roles.items()}.get(name) for name in self.mesh.edges]
        return polygon_bin_hopper(self.mesh.polygon, edge_roles, self.geometry.axisymmetric,
                                  self.mesh.size)

    # --- mesh ----------------------------------------------------------------------------
    def stored_mesh_name(self) -> str | None:
        """Name of the stored mesh in meshes/ that this scene's geometry is, if any."""
        if self.mesh.file or self.mesh.script or self.mesh.polygon \
                or isinstance(self.geometry, Silo3D):  # a 3-D silo is meshed for its run
            return None
        meshed = (dataclasses.replace(self.geometry, model="half")
                  if self.geometry.axisymmetric else self.geometry)  # the same mesh
        for name, geom in DEFAULT_MESHES.items():
            if geom == meshed:
                return name
        return None

    def mesh_path(self) -> Path | None:
        """The .msh this scene reads, or None if it must be generated."""
        if self.mesh.file:
            path = Path(self.mesh.file)
            return path if path.is_absolute() else Path(self.base_dir) / path
        stored = self.stored_mesh_name()
        return MESH_DIR / f"{stored}.msh" if stored else None

    def to_dict(self) -> dict:
        out = {"name": self.name, "description": self.description}
        for section in SECTIONS:
            out[section] = dataclasses.asdict(getattr(self, section))
        if isinstance(self.geometry, Silo3D):
            out["geometry"] = {"model": Silo3D.model, **out["geometry"]}
        out["mesh"]["parameters"] = self.mesh.arguments  # written as [mesh.parameters]
        out["material"]["viscous_parameters"] = self.material.viscous_arguments
        out["boundaries"] = {n: {k: v for k, v in dataclasses.asdict(s).items()
                                 if k != "role" or v} for n, s in self.boundaries.items()}
        return out

    def to_toml(self) -> str:
        return dump_toml(self.to_dict())


SECTIONS = {"mesh": MeshSpec, "geometry": BinHopper, "material": MaterialSpec,
            "loading": LoadingSpec, "initial": InitialSpec, "time": TimeSpec, "solver": SolverSpec,
            "output": OutputSpec}


# --- loading ------------------------------------------------------------------------------
MAX_INTEGER = 2 ** 31 - 1
def _coerce(value, hint, where: str):
    """Check `value` against a dataclass field's type hint; ints are accepted as floats."""
    origin = typing.get_origin(hint)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(where, f"expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise SceneError(where, f"expected a finite number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(where, f"expected an integer, got {value!r}")
        if abs(value) > MAX_INTEGER:  # PETSc and the step counters take 32-bit integers
            raise SceneError(where, f"must lie in [-{MAX_INTEGER}, {MAX_INTEGER}], got {value}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise SceneError(where, f"expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise SceneError(where, f"expected a string, got {value!r}")
        return value
    if hint == MeshParameters:
        if not isinstance(value, dict):
            raise SceneError(where, f"expected a table of name = value, got {value!r}")
        return tuple(value.items())  # MeshSpec checks the names and values
    if hint == LawParameters:
        if not isinstance(value, dict):
            raise SceneError(where, f"expected a table of name = number, got {value!r}")
        return tuple((str(k), _coerce(v, float, f"{where}.{k}")) for k, v in value.items())
    if hint is tuple or origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise SceneError(where, f"expected a list, got {value!r}")
        args = typing.get_args(hint)
        if args and args[0] is float:
            return tuple(_coerce(v, float, where) for v in value)
        return tuple(value)
    return value


def _build(cls, table, where: str):
    if not isinstance(table, dict):
        raise SceneError(where, f"expected a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in table.items():
        if key not in names:
            raise SceneError(key_field(where, key),
                             f"unknown key (known: {', '.join(sorted(names))})")
        kwargs[key] = _coerce(value, hints[key], key_field(where, key))
    try:
        return cls(**kwargs)
    except SceneError:
        raise
    except (TypeError, ValueError) as err:
        raise SceneError(where, str(err)) from None


def _build_section(section: str, cls, table):
    """A section's dataclass; [geometry] with model = "3d" is a three-dimensional silo."""
    if section == "geometry" and isinstance(table, dict) and table.get("model") == Silo3D.model:
        return Silo3D.from_table({k: v for k, v in table.items() if k != "model"})
    return _build(cls, table, section)


def scene_from_dict(data: dict, base_dir: str = ".") -> Scene:
    known = set(SECTIONS) | {"name", "description", "boundaries"}
    for key in data:
        if key not in known:
            raise SceneError(key_field("", key),
                             f"unknown key (known: {', '.join(sorted(known))})")
    kwargs = {}
    for key in ("name", "description"):
        if key in data:
            kwargs[key] = _coerce(data[key], str, key)
    for section, cls in SECTIONS.items():
        if section in data:
            kwargs[section] = _build_section(section, cls, data[section])
    boundaries = {}
    raw = data.get("boundaries", {})
    if not isinstance(raw, dict):
        raise SceneError("boundaries", "expected a table of named boundaries")
    for name, table in raw.items():
        where = key_field("boundaries", name)
        if not isinstance(table, dict) or "kind" not in table:
            raise SceneError(f"{where}.kind", "every boundary needs a kind "
                             f"({', '.join(BOUNDARY_KINDS)})")
        kind = table["kind"]
        if not isinstance(kind, str) or kind not in BOUNDARY_KINDS:  # a list is unhashable
            raise SceneError(f"{where}.kind",
                             f"{kind!r} is not one of {', '.join(BOUNDARY_KINDS)}")
        boundaries[name] = _build(BOUNDARY_KINDS[kind], table, where)
    kwargs["boundaries"] = boundaries
    return Scene(base_dir=str(base_dir), **kwargs)


def _dotted(path) -> str:
    field_name = ""
    for part in path:
        field_name = key_field(field_name, part)
    return field_name


def _parse_override(text: str) -> tuple[list[str], object]:
    if "=" not in text:
        raise SceneError("--set", f"an override reads KEY=VALUE, e.g. material.E=5e7; got "
                         f"{text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError:
        parsed = {"v": raw.strip()}  # a bare word is a string
    if set(parsed) != {"v"}:  # "1\nw = 2": the rest would be dropped without a word
        raise SceneError(_dotted(key.split(".")), f"the value {raw!r} is more than one "
                         "TOML value")
    return key.split("."), parsed["v"]


def apply_overrides(data: dict, overrides: typing.Iterable[str]) -> dict:
    for text in overrides:
        path, value = _parse_override(text)
        table = data
        for part in path[:-1]:
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise SceneError(_dotted(path), "is not inside a table")
        table[path[-1]] = value
    return data


def builtin_scenes() -> list[str]:
    return sorted(p.stem for p in SCENE_DIR.glob("*.toml"))


def scene_file(name_or_path: str) -> Path:
    """The scene file a name or path means: a file of that path, else a built-in scene. A
    folder of that name (the output of `run.py discharge -o discharge`) is not a scene."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.is_file():
        if not path.exists():
            raise SceneError("scene", f"no scene file {path}")
        return path
    builtin = SCENE_DIR / f"{name_or_path}.toml"
    if not builtin.exists():
        raise SceneError("scene", f"'{name_or_path}' is neither a scene file nor a built-in "
                         f"scene ({', '.join(builtin_scenes())})")
    return builtin


def load_scene(name_or_path: str, overrides: typing.Iterable[str] = (),
               allow_script: bool = False) -> Scene:
    """A built-in scene by name, or a TOML file, with KEY=VALUE overrides applied.

    A scene file is data, and people send each other scenes: one that names a
    `mesh.script` (Python, run to build the mesh) is refused unless the caller trusts it
    with `allow_script = True` (`run.py --allow-script`). `mesh.polygon` needs no trust.
    """
    path = scene_file(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SceneError("scene", f"{path} is not valid TOML: {err}") from None
    data = apply_overrides(data, overrides)
    # Built-in scenes name meshes relative to the project; user scenes relative to themselves.
    base = MESH_DIR.parent if path.parent == SCENE_DIR else path.parent
    scene = scene_from_dict(data, base_dir=str(base))
    if scene.mesh.script and not allow_script:
        raise SceneError("mesh.script", f"'{scene.mesh.script}' is Python that this run would "
                         "execute; run it only if you trust it (run.py --allow-script), or "
                         "describe the body as data with mesh.polygon")
    return scene



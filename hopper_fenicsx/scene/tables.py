"""The tables of a scene file other than [geometry] and [boundaries]: mesh, material, loading,
initial, time, solver and output, each a frozen dataclass that checks its own keys."""
from __future__ import annotations

import dataclasses
import math
import re
import typing
from dataclasses import dataclass

import numpy as np

from hopper_fenicsx.errors import SceneError, key_field
from hopper_fenicsx.materials import interface as materials
from hopper_fenicsx.scene.checks import RANGES, _prescribed, _require, _within
from hopper_fenicsx.scene.expressions import constant_or_parse
from hopper_fenicsx.scene.geometry import (
    LENGTH_RANGE,
    MAX_CELLS,
    estimated_cells,
)


def _polygon_vertices(polygon) -> tuple:
    """[[x, y], ...] with numbers or constant expressions -> ((x, y), ...) of floats."""
    _require(isinstance(polygon, (list, tuple)) and len(polygon) >= 3, "mesh.polygon",
             "expected a list of at least 3 vertices [x, y]")
    vertices = []
    for i, vertex in enumerate(polygon):
        where = f"mesh.polygon[{i}]"
        _require(isinstance(vertex, (list, tuple)) and len(vertex) == 2, where,
                 f"expected a vertex [x, y], got {vertex!r}")
        point = []
        for value in vertex:
            _require(not isinstance(value, bool), where, f"expected a number, got {value!r}")
            expression = constant_or_parse(value, (), where)  # SceneError if not constant
            number = float(expression.value())
            _require(math.isfinite(number), where, f"expected a finite number, got {value!r}")
            _require(abs(number) <= LENGTH_RANGE[1], where, f"a coordinate lies in "
                     f"[-{LENGTH_RANGE[1]:g}, {LENGTH_RANGE[1]:g}] m, got {value!r}")
            point.append(number)
        vertices.append(tuple(point))
    return tuple(vertices)


def _check_polygon(vertices, edges, size) -> None:
    """A simple polygon, counter-clockwise or not, with one valid name per edge."""
    n = len(vertices)
    _require(isinstance(edges, (list, tuple)) and len(edges) == n, "mesh.edges",
             f"expected one boundary name per polygon edge ({n}), got {edges!r}")
    for name in edges:
        _require(isinstance(name, str) and bool(_NAME.fullmatch(name)), "mesh.edges",
                 f"an edge name is letters, digits, '-', '_' (got {name!r})")
    points = np.asarray(vertices)
    span = float(np.ptp(points, axis=0).max())
    _require(span > 0, "mesh.polygon", "the vertices are all at one point")
    _require(span >= LENGTH_RANGE[0], "mesh.polygon", f"the body spans {span:.3g} m, less "
             f"than {LENGTH_RANGE[0]:g} m")
    lengths = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    _require(bool(np.all(lengths > 1e-9 * span)), "mesh.polygon",
             "two consecutive vertices coincide")
    x, y = points[:, 0], points[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    _require(abs(area) > 1e-9 * span ** 2, "mesh.polygon", "the polygon encloses no area")
    for i in range(n):  # no two non-adjacent edges cross
        for j in range(i + 2, n):
            if (j + 1) % n == i:
                continue
            if _segments_cross(points[i], points[(i + 1) % n], points[j], points[(j + 1) % n]):
                raise SceneError("mesh.polygon", f"edges {i} and {j} cross: the polygon "
                                 "must be simple")
    _require(isinstance(size, (int, float)) and 0 < size, "mesh.size",
             f"a polygon needs a cell size > 0, got {size!r}")
    cells = estimated_cells(abs(area), size)
    _require(cells <= MAX_CELLS, "mesh.size", f"{size} m would make about {cells:.2g} cells "
             f"(limit {MAX_CELLS:.0e})")


def _segments_cross(a, b, c, d) -> bool:
    def side(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    d1, d2, d3, d4 = side(c, d, a), side(c, d, b), side(a, b, c), side(a, b, d)
    return ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4)


_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


# A [mesh.parameters] table: (name, value) pairs, sorted by name, so that the frozen spec
# holds no mutable dict and two scenes with the same table compare equal.
MeshParameters = tuple[tuple[str, typing.Union[int, float, str]], ...]
LawParameters = tuple[tuple[str, float], ...]  # a rate law's own parameters, by name


@dataclass(frozen=True)
class MeshSpec:
    """Where the mesh comes from: a .msh `file`, a `polygon` (data: its vertices, a name
    for each edge, a cell size), a `script` (Python: only with load_scene's allow_script),
    or none of them: the [geometry] bin-hopper."""
    # What each key means and which values it takes (docs/scenes.md, scene/reference.py):
    # key -> (allowed values, meaning).
    FIELD_DOC = {
        "file": ("a path (relative to the scene file); one of file, polygon, script",
                 "a 2-D gmsh .msh file with named boundaries"),
        "polygon": ("at least 3 vertices [x, y], numbers or constant expressions, forming a "
                    "simple polygon that encloses an area",
                    "the body as data: its vertices in order, meshed by gmsh"),
        "edges": ("one name per polygon edge, each 1-64 letters, digits, '-', '_'",
                  "edges[i] names the boundary from vertex i to vertex i + 1"),
        "size": ("> 0 with a polygon (at most 2e6 cells), else 0",
                 "the polygon's cell size, m"),
        "script": ("a Python file; run only with run.py --allow-script; one of file, polygon, "
                   "script", "a Python file whose build_model() makes a named 2-D gmsh model"),
        "parameters": ("names are Python identifiers, values numbers or strings; only with "
                       "script", "keyword arguments of the script's build_model()"),
    }
    file: str = ""
    # The body as data: vertices [x, y] in order (numbers, or constant expressions such as
    # "0.2 * cos(35 * pi / 180)"), `edges[i]` naming the edge from vertex i to vertex i + 1
    # (the last closes the loop), meshed by gmsh with cells of about `size` metres.
    polygon: tuple = ()
    edges: tuple = ()
    size: float = 0.0
    script: str = ""  # a Python file whose build_model() makes a named 2-D gmsh model
    # Keyword arguments of the script's build_model(**parameters): numbers and strings.
    # A dict is accepted too (the Python API) and stored as MeshParameters.
    parameters: MeshParameters = ()

    def __post_init__(self):
        sources = [name for name, given in (("file", self.file), ("script", self.script),
                                            ("polygon", self.polygon)) if given]
        _require(len(sources) <= 1, f"mesh.{sources[-1] if sources else 'file'}",
                 "give one of mesh.file, mesh.polygon and mesh.script, not "
                 + " and ".join(f"mesh.{name}" for name in sources))
        if self.polygon or self.edges:
            object.__setattr__(self, "polygon", _polygon_vertices(self.polygon))
            _check_polygon(self.polygon, self.edges, self.size)
        else:
            _require(self.size == 0.0, "mesh.size", "a cell size needs a mesh.polygon")
        pairs = self.parameters
        if isinstance(pairs, typing.Mapping):
            pairs = pairs.items()
        pairs = tuple(tuple(pair) for pair in pairs)
        for pair in pairs:
            _require(len(pair) == 2 and isinstance(pair[0], str), "mesh.parameters",
                     f"expected name = value pairs, got {pair!r}")
            name, value = pair
            where = key_field("mesh.parameters", name)
            _require(name.isidentifier(), where, "must be a Python identifier: it is passed "
                     "to build_model() as a keyword argument")
            # Scalars only: a mesh needs sizes and names, and the TOML round trip stays exact.
            _require(isinstance(value, (int, float, str)) and not isinstance(value, bool),
                     where, f"expected a number or a string, got {value!r}")
            _require(not isinstance(value, float) or math.isfinite(value), where,
                     f"expected a finite number, got {value!r}")
        _require(len({name for name, _ in pairs}) == len(pairs), "mesh.parameters",
                 "a parameter is given twice")
        _require(not pairs or bool(self.script), "mesh.parameters",
                 "parameters are passed to mesh.script's build_model(); this scene has no "
                 "mesh.script")
        object.__setattr__(self, "parameters", tuple(sorted(pairs)))

    @property
    def arguments(self) -> dict:
        """The keyword arguments of build_model()."""
        return dict(self.parameters)


# material.tension_cutoff's "none": TOML has no null, and a cut-off is never negative.
NO_TENSION_CUTOFF = -1.0


@dataclass(frozen=True)
class MaterialSpec:
    # What each key means and which values it takes (docs/scenes.md, scene/reference.py):
    # key -> (allowed values, meaning).
    FIELD_DOC = {
        "model": ('"elastic" | "mohr_coulomb"', "the material law"),
        "rho": ("> 0", "density, kg/m3"),
        "E": ("> 0", "Young's modulus, Pa"),
        "nu": ("(-1, 0.5)", "Poisson's ratio"),
        "phi": ("[0, 90)", "friction angle, degrees"),
        "psi": ("[0, phi]", "dilatancy angle, degrees (psi < phi: non-associated flow)"),
        "c": (">= 0", "cohesion, Pa"),
        "viscosity": (">= 0", "viscosity mu of the Newtonian viscous stress 2 mu dev(d), Pa s "
                              "(0: none); mu_i: the least viscosity (0: rho d sqrt(g d))"),
        "tension_cutoff": ("-1 (none), or 0 to c cot(phi); mohr_coulomb only",
                           "the largest admissible principal stress, Pa"),
        "viscous": ('"newtonian" | "mu_i"', "the rate-dependent part added to the material's "
                    "stress: the paper's Newtonian law, or the mu(I) excess over Mohr-Coulomb "
                    "(docs/mu-i.md)"),
        "viscous_parameters": ("a table of name = number; none for newtonian; mu_i: mu_2, I_0, "
                               "grain_size, grain_density or solid_fraction, mu_s (checked "
                               "against sin(phi))", "the rate law's parameters other than "
                               "viscosity"),
    }
    model: str = "elastic"  # materials.interface.MATERIALS
    rho: float = 1600.0  # kg/m3
    E: float = 5.0e7  # Pa
    nu: float = 0.3
    phi: float = 30.0  # friction angle, degrees
    psi: float = 0.0  # dilatancy angle, degrees
    c: float = 0.0  # cohesion, Pa
    viscosity: float = 0.0  # mu of the Newtonian viscous part, Pa s
    # Mohr-Coulomb only: the largest admissible principal stress (Pa), 0 <= it <= c cot(phi);
    # NO_TENSION_CUTOFF (-1) means none.
    tension_cutoff: float = NO_TENSION_CUTOFF
    viscous: str = "newtonian"  # the rate-dependent part (materials.interface.RATE_LAWS)
    # The rate law's parameters other than material.viscosity (none for "newtonian").
    viscous_parameters: LawParameters = ()

    def __post_init__(self):
        _require(self.rho > 0, "material.rho", f"density must be > 0, got {self.rho}")
        # Magnitudes whose derived constants stay finite (RANGES); each law owns the rest of
        # its parameters' ranges (materials.interface).
        _within(self.rho, "material.rho", "material.rho", "density", "kg/m3")
        for name, what, unit in (("E", "Young's modulus", "Pa"), ("c", "cohesion", "Pa"),
                                 ("viscosity", "viscosity", "Pa s")):
            value = getattr(self, name)
            if isinstance(value, (int, float)) and math.isfinite(value) and value >= 0:
                _within(value, f"material.{name}", f"material.{name}", what, unit)
        if self.tension_cutoff_or_none is not None:
            # Not silently ignored: an elastic material has no yield surface to cut.
            _require(self.model == "mohr_coulomb", "material.tension_cutoff",
                     f"applies to model = \"mohr_coulomb\" only ({NO_TENSION_CUTOFF}: none)")
        pairs = self.viscous_parameters
        pairs = tuple(sorted((pairs.items() if isinstance(pairs, typing.Mapping) else pairs)))
        object.__setattr__(self, "viscous_parameters", pairs)
        # The model and the rate law own their parameters' ranges (materials.interface).
        materials.check(self)

    @property
    def viscous_arguments(self) -> dict:
        """The rate law's own parameters, by name."""
        return dict(self.viscous_parameters)

    @property
    def tension_cutoff_or_none(self) -> float | None:
        """The cut-off as material.MohrCoulomb takes it: None for NO_TENSION_CUTOFF."""
        return None if self.tension_cutoff == NO_TENSION_CUTOFF else self.tension_cutoff

    @property
    def lateral_pressure_ratio(self) -> float:
        """K of confined elastic filling, nu / (1 - nu)."""
        return self.nu / (1.0 - self.nu)


@dataclass(frozen=True)
class LoadingSpec:
    # What each key means and which values it takes (docs/scenes.md, scene/reference.py):
    # key -> (allowed values, meaning).
    FIELD_DOC = {
        "gravity": (">= 0", "gravitational acceleration acting in -y, m/s2"),
        "ramp_time": (">= 0 (0: at once)", "gravity grows linearly from 0 to full over this "
                                           "time, s"),
        "quasi_static": ("true | false", "true: no inertia, a small-displacement fill; false: "
                         "inertia, momentum convection and stress transport through a fixed "
                         "region"),
    }
    gravity: float = 9.81  # m/s2, acting in -y
    ramp_time: float = 1.0  # gravity grows linearly from 0 to full over this time
    # Quasi-static: no inertia and a Lagrangian (small-displacement) view of the fill.
    # Dynamic (false): inertia rho (v - v^n)/dt, momentum convection rho (grad v) v and the
    # stress convection of an Eulerian region through which the material flows.
    quasi_static: bool = True

    def __post_init__(self):
        _require(self.gravity >= 0, "loading.gravity", f"must be >= 0, got {self.gravity}")
        _require(self.ramp_time >= 0, "loading.ramp_time", f"must be >= 0, got {self.ramp_time}")
        _within(self.gravity, "loading.gravity", "loading.gravity", unit="m/s2")
        _within(self.ramp_time, "loading.ramp_time", "loading.ramp_time", unit="s")

    def gravity_at(self, t: float) -> float:
        if self.ramp_time == 0:
            return self.gravity
        return self.gravity * min(1.0, t / self.ramp_time)


INITIAL_VELOCITY_VARIABLES = ("x", "y")


@dataclass(frozen=True)
class InitialSpec:
    """Where a run starts: at rest and stress-free, or from the end of another scene."""
    # What each key means and which values it takes (docs/scenes.md, scene/reference.py):
    # key -> (allowed values, meaning).
    FIELD_DOC = {
        "from_scene": ('a built-in scene or a scene file (relative to this one); "": none',
                       "a scene run first on the same mesh and material, whose end state is "
                       "this run's start"),
        "velocity": ("[] (at rest) or [vx, vy], numbers or expressions in x, y; only with "
                     "loading.quasi_static = false", "the velocity at t = 0, m/s"),
    }
    # A built-in scene or a scene file (relative to this one), run first on the same mesh;
    # its committed stress, wall histories and plastic strain become this run's t = 0.
    from_scene: str = ""
    # [vx, vy] at t = 0, each a number or an expression in x, y; empty: at rest. With
    # from_scene it replaces the preceding scene's final (rest) velocity.
    velocity: tuple = ()

    def __post_init__(self):
        _require(len(self.velocity) in (0, 2), "initial.velocity",
                 "needs two components [vx, vy] (or none: at rest)")
        for value in self.velocity:  # a bad expression is a scene error now, not mid-run
            _prescribed(value, INITIAL_VELOCITY_VARIABLES, "initial.velocity", "velocity")

    def velocity_expressions(self) -> tuple:
        """The components as `expressions.Expression`s in x, y (empty: at rest)."""
        return tuple(constant_or_parse(value, INITIAL_VELOCITY_VARIABLES, "initial.velocity")
                     for value in self.velocity)


# The time integrators (model.time_scheme says what each is).
TIME_SCHEMES = ("backward_euler", "bdf2")


@dataclass(frozen=True)
class TimeSpec:
    # What each key means and which values it takes (docs/scenes.md, scene/reference.py):
    # key -> (allowed values, meaning).
    FIELD_DOC = {
        "dt": ("> 0", "the step size, s; also the largest the step control returns to"),
        "t_end": ("> 0", "the end time, s"),
        "dt_min": ("[0, dt] (0: dt / 64)", "the floor of the retry halvings, s"),
        "grow_after": (">= 1", "good steps at a reduced dt before it doubles back"),
        "max_cfl": (">= 0 (0: no cap)", "cap on the stress convection's Courant number "
                                        "(dynamic scenes)"),
        "error_estimate": ("true | false", "also run a companion at 2 dt and state this "
                           "run's time error in summary.json"),
        "scheme": (" | ".join(TIME_SCHEMES), "the time integrator: backward Euler (the "
                   "paper's, first order) or the two-step BDF2 (second order)"),
    }
    dt: float = 0.1  # the step size; also the largest one the step control returns to
    t_end: float = 1.0
    dt_min: float = 0.0  # floor of the retry halvings (0: dt / 64)
    grow_after: int = 4  # good steps at a reduced dt before it doubles back
    # Cap on the stress convection's Courant number (0: no cap). The explicit upwind
    # convection of a dynamic scene is bounded only for CFL <= 1 (convection.py).
    max_cfl: float = 0.5
    # Also run a companion at 2 dt and state this run's time-discretisation error of the
    # wall pressures in summary.json (time_error.py); costs about half a run more.
    error_estimate: bool = False
    # The time integrator (model.time_scheme): the paper's backward Euler, or BDF2.
    scheme: str = "backward_euler"

    def __post_init__(self):
        _require(self.dt > 0 and math.isfinite(self.dt), "time.dt", f"must be > 0, got {self.dt}")
        _within(self.dt, "time.dt", "time.dt", unit="s")
        _require(self.t_end > 0, "time.t_end", f"must be > 0, got {self.t_end}")
        _within(self.t_end, "time.t_end", "time.t_end", unit="s")
        _require(0 <= self.dt_min <= self.dt, "time.dt_min",
                 f"must lie in [0, dt = {self.dt}], got {self.dt_min}")
        # A floor far below dt would halve a failing step a thousand times before giving up.
        floor = RANGES["time.dt"][0]
        _require(self.dt_min == 0 or self.dt_min >= floor, "time.dt_min",
                 f"must be 0 (dt / 64) or >= {floor:g} s, got {self.dt_min}")
        _require(self.grow_after >= 1, "time.grow_after", f"must be >= 1, got {self.grow_after}")
        _require(0 <= self.max_cfl, "time.max_cfl", f"must be >= 0, got {self.max_cfl}")
        _within(self.max_cfl, "time.max_cfl", "time.max_cfl")
        _require(self.scheme in TIME_SCHEMES, "time.scheme",
                 f"must be one of {', '.join(TIME_SCHEMES)}, got {self.scheme!r}")

    @property
    def dt_floor(self) -> float:
        return self.dt_min if self.dt_min > 0 else self.dt / 64

    @property
    def steps(self) -> int:
        """Steps at the nominal dt (more if output times or retries split them)."""
        return max(1, int(math.ceil(self.t_end / self.dt - 1e-9)))


JACOBIAN_MODES = ("frozen", "newton", "refresh")
LINE_SEARCHES = ("auto", "basic", "bt", "l2", "cp")
TANGENTS = ("consistent", "elastic")  # the Jacobian's stress block
LINEAR_SOLVERS = ("auto", "direct", "krylov", "amg")
VOLUMETRIC_FORMS = ("full", "cell_mean")  # SolverSpec.volumetric
# solver.linear = "auto" takes the multigrid for a 3-D mesh of more velocity dofs than this,
# the LU otherwise: where the 3-D discharge's cost a step by LU (0.3 factorisations and 1.2
# solves a step, its factors kept) meets GAMG's (benchmarks/scaling_3d.py: both near 5 s
# at 1.1e5 dofs, LU's growing as dofs^1.67, GAMG's as dofs^1.17) and LU's memory reaches
# 2.6 GB a rank. A section stays on LU, faster at every size measured (docs/performance.md).
AUTO_MULTIGRID_DOFS = 100_000
# solver.stick_penalty = "auto" by the volumetric form: (full, cell_mean). B-bar unlocks
# the flow beside the walls, and at 100 the stick band |dv_t| < mu_w p_n / (k_t dt) is then
# narrower than a Newton step's change of slip velocity: the default 3-D discharge's gate
# opening with cell_mean failed at 100 and takes 206 iterations in 0.02 s at 10. The full
# form stays at 100, where the stored studies ran: 10 moves the bin-hopper transition's
# band by about 9% in a fill (docs/three-d.md, "The wall's stick stiffness").
AUTO_STICK_PENALTY = {"full": 100.0, "cell_mean": 10.0}


@dataclass(frozen=True)
class SolverSpec:
    # What each key means and which values it takes (docs/scenes.md, scene/reference.py):
    # key -> (allowed values, meaning).
    FIELD_DOC = {
        "degree": ("1 | 2", "the velocity's Lagrange degree"),
        "jacobian": ('"refresh" | "newton" | "frozen"', "when the Jacobian is assembled: "
                     "kept while iterations contract (refresh), every iteration (newton), "
                     "once a step (frozen, the paper's quasi-Newton)"),
        "linear": ('"auto" | "direct" | "krylov" | "amg"', "how an iteration solves: LU, "
                   "GMRES on the exact action preconditioned by the LU, or GMRES with "
                   "algebraic multigrid; auto: the multigrid for a 3-D mesh of more than "
                   f"{AUTO_MULTIGRID_DOFS:.0e} velocity dofs, LU otherwise"),
        "volumetric": ('"full" | "cell_mean"', "the volumetric strain a Mohr-Coulomb "
                       "point's stress sees: its own, or its cell's mean (B-bar; plane and "
                       "3-D meshes)"),
        "tangent": ('"consistent" | "elastic"', "the stress block of the Jacobian"),
        "line_search": ('"auto" | "basic" | "bt" | "l2" | "cp"', "PETSc SNES line search; "
                        "auto: bt, and cp on dynamic steps with the dynamic step viscosity"),
        "refresh_ratio": ("(0, 1)", "a kept Jacobian is kept while each iteration contracts "
                          "the residual by this factor"),
        "max_iterations": ("> 0", "nonlinear iterations a step may take"),
        "stall_iterations": (">= 0 (0: off)", "a step fails when its residual has not come "
                             "10% below its smallest in this many iterations"),
        "creep_iterations": (">= 0 (0: off)", "a dynamic step fails when its smallest "
                             "residual has not halved in this many iterations"),
        "rtol": ("> 0", "residual tolerance relative to the step's first residual"),
        "atol": ("> 0", "residual tolerance relative to the fill's weight"),
        "divergence_factor": ("> 1", "a residual this many times the first one diverges"),
        "penalty": ("> 0", "wall penalty stiffness, as penalty * E / h"),
        "stick_penalty": ('"auto" | > 0', "a friction wall's tangential stiffness while it "
                          "sticks, as stick_penalty * E / h; auto: 10 with volumetric = "
                          "cell_mean, 100 otherwise"),
        "step_viscosity": ("[0, 1] (0: none)", "quasi-static Mohr-Coulomb scenes: a dashpot "
                           "of viscosity step_viscosity * E * dt on the step's change of "
                           "velocity"),
        "dynamic_step_viscosity": ("[0, 1] (0: never)", "dynamic Mohr-Coulomb scenes: the "
                                   "viscosity topped up to this * E * dt where it is below"),
        "petsc": ("PETSc options", 'extra PETSc options, e.g. "-snes_monitor"'),
    }
    degree: int = 2  # velocity: Lagrange P1 or P2
    # When the Jacobian matrix is assembled (and LU-factored). "refresh" (the default):
    # kept across iterations and steps while each iteration on it contracts the residual
    # refresh_ratio-fold, reassembled at the iterate otherwise (modified Newton); an attempt
    # that fails on a kept matrix is made again by Newton, so it completes what Newton does
    # (docs/performance.md). "newton": every iteration, the exact derivative of the
    # residual. "frozen": once per step, at the step's first iterate (the paper's
    # quasi-Newton, eq. 28).
    jacobian: str = "refresh"
    # How an iteration solves for its correction with a frozen or refreshed matrix.
    # "direct": with its LU alone (with jacobian = "frozen", the paper's chord iteration).
    # "krylov": GMRES on the current iterate's exact Jacobian (applied matrix-free),
    # preconditioned by that LU. With jacobian = "newton" the solve is direct either way.
    # "amg": no LU at all: GMRES on the assembled matrix, preconditioned by PETSc's algebraic
    # multigrid (GAMG, the rigid-body modes as its near-nullspace), for meshes where the
    # factorisation's time and memory grow too fast (benchmarks/scaling.py).
    # "auto" (the default): "amg" for a 3-D mesh of more than AUTO_MULTIGRID_DOFS velocity
    # dofs, "direct" otherwise (SolverSpec.resolved).
    linear: str = "auto"
    # The volumetric strain a Mohr-Coulomb point's stress sees. "full" (the default): its
    # own. "cell_mean" (B-bar): its cell's mean, one volumetric constraint a cell
    # (model.volumetric). A P2 tetrahedron has about as many velocity dofs as degree-2
    # points, so in isochoric plastic flow (psi = 0) the full form locks at a silo's outlet:
    # the 3-D discharge ran at 14% of the axisymmetric rate at mesh 0.2, 66% at 0.15;
    # cell_mean 46% and 83% (docs/three-d.md, "The volumetric strain"). Not yet the 3-D
    # default: its fill took 74% more iterations and its gate opening failed at dt = 0.002
    # and 0.001 s on the default 3-D mesh, where the full form's takes 0 retries.
    volumetric: str = "full"
    tangent: str = "consistent"  # stress block of the Jacobian: one of TANGENTS
    # PETSc SNES line search: basic (none), bt, l2, cp, or "auto": bt, except cp on the
    # dynamic steps that carry the dynamic step viscosity (docs/performance.md says
    # what was measured). Backtracking on the residual norm is what the nonsmooth return
    # maps need (a full Newton step from the stress-free state overshoots the yield and
    # friction switches).
    line_search: str = "auto"
    # Measured on the default discharge's steady flow (t = 2 to 2.1 s, 2 ranks): 0.005,
    # 0.02, 0.1 and 0.3 took 72.8, 71.4, 89.8 and 104 ms a step, Newton 109 (3.5 iterations
    # and 3.5 factorisations a step; 0.02: 3.8 and 2.7). A kept matrix does best at a step's
    # first iteration, which from v^n contracts by 0.1-0.6 with a fresh one too.
    refresh_ratio: float = 0.02
    max_iterations: int = 200
    # A step stops as failed (DIVERGED_STALLED) when its residual has not come 10% below
    # its smallest so far in this many iterations; 0: only max_iterations stops it. Newton
    # in the gate opening on mesh 0.1 goes up to 6 iterations without such a low and then
    # converges; failed steps ran to max_iterations (200) before.
    stall_iterations: int = 30
    # A dynamic step outside continuation also stops (DIVERGED_STALLED) when its smallest
    # residual has not halved in this many iterations: it creeps (the line search takes a
    # few percent an iteration across the plastic switches), and the same step at dt / 2
    # converges in 6-8. The discharge's gate opening (2 ranks, step_cost.py), to 0.04 s at
    # mesh 0.0125: 8.7 s a step with 50, 12.2 s with 30, 11.8 s without; to 0.1 s at
    # 0.025: 624 ms a step with none and 782 with 30, whose two retries stopped steps that
    # converge within 45 iterations. 0: off. Quasi-static steps are left to
    # stall_iterations: their retry is a continuation, dearer than a creeping fill step.
    creep_iterations: int = 50
    rtol: float = 1e-8  # on the residual norm, relative to the step's first residual
    # On the residual norm, relative to the weight of the fill: a force imbalance of 1e-5 of
    # the weight. The default discharge (2 ranks) against 1e-6: 3328 against 3788
    # iterations and 2339 against 2684 factorisations, 0.86 of the time (one pair); its wall
    # pressures differ by at most 2.4e-3 of the largest at the output times (8e-5 up to
    # 0.2 s, the flow carries the difference on), as much as two 2-rank runs at 1e-6 of the
    # same code differed (1.6e-3: one took another path in its fill, 2.7e-6 apart at t = 0),
    # and 20 times below the work-precision study's temporal error of that run (5% in
    # segment forces). 1e-6 against 1e-9 had saved 0.74 of 4.27 iterations a
    # step for 7e-4. The rounding floor of the assembled residual is about 2e-11.
    atol: float = 1e-5
    divergence_factor: float = 1e6  # a residual this many times the first one diverges
    penalty: float = 100.0  # wall penalty stiffness: penalty * E / h
    # A friction wall's tangential stiffness while it sticks, stick_penalty * E / h: the
    # elastic slip a stuck node takes before it slides is mu_w p_n h / (stick_penalty E).
    # "auto": AUTO_STICK_PENALTY, by the volumetric form.
    stick_penalty: float | str = "auto"
    # Quasi-static Mohr-Coulomb scenes: a dashpot of viscosity step_viscosity * E * dt on
    # the step's change of velocity, which makes the rate-independent step solvable on any
    # mesh (forms.bulk_terms); 0: none, the step's own equations.
    step_viscosity: float = 3e-2
    # Dynamic Mohr-Coulomb scenes: the material's viscosity topped up to
    # dynamic_step_viscosity * E * dt where it is below (steps longer than the paper's);
    # 0: never.
    dynamic_step_viscosity: float = 1e-2
    petsc: str = ""  # extra PETSc options, e.g. "-snes_linesearch_type bt -snes_monitor"

    def resolved(self, dim: int, dofs: int) -> SolverSpec:
        """This spec with its "auto" settings made what a mesh of dimension `dim` with
        `dofs` velocity dofs gets: `linear` (AUTO_MULTIGRID_DOFS), and `stick_penalty`
        (AUTO_STICK_PENALTY, by the volumetric form)."""
        spec = self
        if spec.linear == "auto":
            multigrid = dim == 3 and dofs > AUTO_MULTIGRID_DOFS
            spec = dataclasses.replace(spec, linear="amg" if multigrid else "direct")
        if spec.stick_penalty == "auto":
            spec = dataclasses.replace(spec, stick_penalty=AUTO_STICK_PENALTY[spec.volumetric])
        return spec

    def __post_init__(self):
        _require(self.degree in (1, 2), "solver.degree", f"must be 1 or 2, got {self.degree}")
        _require(self.jacobian in JACOBIAN_MODES, "solver.jacobian",
                 f"'{self.jacobian}' is not one of {', '.join(JACOBIAN_MODES)}")
        _require(self.linear in LINEAR_SOLVERS, "solver.linear",
                 f"'{self.linear}' is not one of {', '.join(LINEAR_SOLVERS)}")
        _require(self.volumetric in VOLUMETRIC_FORMS, "solver.volumetric",
                 f"'{self.volumetric}' is not one of {', '.join(VOLUMETRIC_FORMS)}")
        _require(self.tangent in TANGENTS, "solver.tangent",
                 f"'{self.tangent}' is not one of {', '.join(TANGENTS)}")
        _require(self.line_search in LINE_SEARCHES, "solver.line_search",
                 f"'{self.line_search}' is not one of {', '.join(LINE_SEARCHES)}")
        _require(0 < self.refresh_ratio < 1, "solver.refresh_ratio",
                 f"must lie in (0, 1), got {self.refresh_ratio}")
        _require(self.max_iterations > 0, "solver.max_iterations", "must be > 0")
        _require(self.stall_iterations >= 0, "solver.stall_iterations", "must be >= 0")
        _require(self.creep_iterations >= 0, "solver.creep_iterations", "must be >= 0")
        _require(self.rtol > 0, "solver.rtol", f"must be > 0, got {self.rtol}")
        _within(self.rtol, "solver.rtol", "solver.rtol")
        _require(self.atol > 0, "solver.atol", f"must be > 0, got {self.atol}")
        _within(self.atol, "solver.atol", "solver.atol")
        _require(self.divergence_factor > 1, "solver.divergence_factor",
                 f"must be > 1, got {self.divergence_factor}")
        _within(self.divergence_factor, "solver.divergence_factor", "solver.divergence_factor")
        _require(self.penalty > 0, "solver.penalty", f"must be > 0, got {self.penalty}")
        _within(self.penalty, "solver.penalty", "solver.penalty")
        if self.stick_penalty != "auto":
            _require(isinstance(self.stick_penalty, (int, float))
                     and not isinstance(self.stick_penalty, bool), "solver.stick_penalty",
                     f'expected "auto" or a number, got {self.stick_penalty!r}')
            _require(self.stick_penalty > 0, "solver.stick_penalty",
                     f"must be > 0, got {self.stick_penalty}")
            _within(self.stick_penalty, "solver.penalty", "solver.stick_penalty")
        _require(0 <= self.step_viscosity <= 1, "solver.step_viscosity",
                 f"must lie in [0, 1], got {self.step_viscosity}")
        _require(0 <= self.dynamic_step_viscosity <= 1, "solver.dynamic_step_viscosity",
                 f"must lie in [0, 1], got {self.dynamic_step_viscosity}")


@dataclass(frozen=True)
class OutputSpec:
    # What each key means and which values it takes (docs/scenes.md, scene/reference.py):
    # key -> (allowed values, meaning).
    FIELD_DOC = {
        "times": ("numbers in [0, time.t_end], increasing",
                  "output times, s; the end time is always "
                  "written"),
        "every": (">= 0 (0: only at times)", "also write every this many steps"),
        "xdmf": ("true | false", "write fields.xdmf"),
        "figures": ("true | false", "write figures/"),
        "residuals": ("true | false", "write residuals.csv: every SNES iteration's residual "
                      "norm"),
        "checkpoint_every": (">= 0 (0: only at output times and the end)",
                             "write checkpoint.h5 every this many steps, at output times "
                             "and at the end"),
    }
    times: tuple[float, ...] = ()  # output times; the end time is always written
    every: int = 0  # also write every this many steps (0: only at `times`)
    xdmf: bool = True
    figures: bool = True
    residuals: bool = False  # residuals.csv: the residual norm of every SNES iteration
    # checkpoint.h5 (for --resume) every this many steps, at output times and at the end;
    # 0: only at output times and the end.
    checkpoint_every: int = 100

    def __post_init__(self):
        _require(self.every >= 0, "output.every", f"must be >= 0, got {self.every}")
        _require(self.checkpoint_every >= 0, "output.checkpoint_every",
                 f"must be >= 0, got {self.checkpoint_every}")
        _require(all(t >= 0 for t in self.times), "output.times", "times must be >= 0")
        _require(all(a < b for a, b in zip(self.times, self.times[1:])), "output.times",
                 f"times must increase, got {list(self.times)}")



"""The set-up pipeline of a run: mesh -> spaces and fields -> boundaries -> named terms -> forms.

`Problem` holds everything a time step needs and nothing about how the steps are driven
(that is `solver.py`) or written (that is `io.py`).
"""
from __future__ import annotations

import contextlib
import math
import shutil
import time
import importlib.util
import tempfile
import typing
from pathlib import Path

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from . import compat, forms, pruning
from .boundaries import make_boundary
from .errors import SceneError
from .geometry import (LENGTH_RANGE, MAX_CELLS, check_msh, physical_names, write_msh,
                       write_polygon_msh)


def prepare_mesh_file(scene, workdir: Path | None = None) -> Path:
    """The .msh to read: a stored or user mesh, or one gmsh writes now (rank 0 only)."""
    path = scene.mesh_path()
    if path is not None:
        if not path.is_file():
            raise SceneError("mesh.file", f"no mesh file {path}")
        if scene.mesh.file:  # a user's file (the stored meshes are known to be whole)
            problem = check_msh(path)
            if problem:
                raise SceneError("mesh.file", f"{path.name} is not a readable gmsh mesh: "
                                 f"{problem}")
        return path
    target = Path(workdir or tempfile.mkdtemp(prefix="hopper-mesh-")) / "mesh.msh"
    try:
        if scene.mesh.polygon:
            write_polygon_msh(scene.mesh.polygon, scene.mesh.edges, scene.mesh.size, target)
        elif scene.mesh.script:
            _mesh_from_script(Path(scene.base_dir) / scene.mesh.script, target,
                              scene.mesh.arguments)
        else:
            write_msh(scene.geometry, target)
    except BaseException:
        if workdir is None:  # the temporary folder made here for a mesh that failed
            shutil.rmtree(target.parent, ignore_errors=True)
        raise
    return target


def _one_line(error: Exception) -> str:
    return f"{type(error).__name__}: {' '.join(str(error).split())}"


def _mesh_from_script(script: Path, target: Path, parameters: dict) -> None:
    """Mesh the model that `script`'s build_model(**parameters) makes. The script is the
    user's code: whatever it raises is reported as a scene error on mesh.script, in one
    line, not as a traceback."""
    if not script.exists():
        raise SceneError("mesh.script", f"no script {script}")
    spec = importlib.util.spec_from_file_location("hopper_mesh_script", script)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as error:
        raise SceneError("mesh.script", f"{script} fails to import: "
                         f"{_one_line(error)}") from None
    if not hasattr(module, "build_model"):
        raise SceneError("mesh.script", f"{script} defines no build_model()")
    import gmsh
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NoPopup", 1)  # never ask (it waited on stdin)
        try:
            module.build_model(**parameters)
        except Exception as error:
            raise SceneError("mesh.script", f"build_model() of {script.name} raised "
                             f"{_one_line(error)}") from None
        field_name = "mesh.parameters" if parameters else "mesh.script"
        _check_script_extent(script, field_name)
        try:
            gmsh.model.mesh.generate(2)
        except Exception as error:
            raise SceneError("mesh.script", f"gmsh cannot mesh the model of {script.name}: "
                             f"{_one_line(error)}") from None
        triangles = sum(len(tags) for tags in gmsh.model.mesh.getElements(2)[1])
        if triangles > MAX_CELLS:
            raise SceneError(field_name, f"the model of {script.name} meshes into {triangles} "
                             f"cells (limit {MAX_CELLS:.0e})")
        gmsh.write(str(target))
    finally:
        gmsh.finalize()


def _check_script_extent(script: Path, field_name: str) -> None:
    """Before gmsh meshes a script's model: its extent within geometry.LENGTH_RANGE (a
    model 1e308 m wide crashed the process minutes later), and a floor on the cell size,
    the uniform size that would make MAX_CELLS cells over its bounding box, so that
    meshing ends in bounded time; the mesh is then refused if it has more than MAX_CELLS."""
    import gmsh
    x0, y0, _, x1, y1, _ = gmsh.model.getBoundingBox(-1, -1)
    low, high = LENGTH_RANGE
    corners = (x0, y0, x1, y1)
    if not all(np.isfinite(corners)) or max(map(abs, corners)) > high \
            or not low <= min(x1 - x0, y1 - y0):
        raise SceneError(field_name, f"the model of {script.name} spans [{x0:.3g}, "
                         f"{x1:.3g}] x [{y0:.3g}, {y1:.3g}] m; coordinates lie within "
                         f"+-{high:g} m and a body spans at least {low:g} m each way")
    floor = float(np.sqrt(2.3 * (x1 - x0) * (y1 - y0) / MAX_CELLS))
    gmsh.option.setNumber("Mesh.MeshSizeMin", floor)
    gmsh.model.mesh.generate(1)  # cheap: the boundary's edges show the sizes asked for
    smallest = math.inf
    tags, xyz, _ = gmsh.model.mesh.getNodes(-1, -1, includeBoundary=True)
    coords = dict(zip(tags, np.asarray(xyz).reshape(-1, 3)))
    for node_tags in gmsh.model.mesh.getElements(1)[2]:
        pairs = np.asarray(node_tags).reshape(-1, 2)
        if len(pairs):
            a = np.array([coords[t] for t in pairs[:, 0]])
            b = np.array([coords[t] for t in pairs[:, 1]])
            smallest = min(smallest, float(np.linalg.norm(a - b, axis=1).min()))
    if smallest < 1.01 * floor:
        raise SceneError(field_name, f"the model of {script.name} asks for cells down to "
                         f"{floor:.3g} m or smaller, which would make more than "
                         f"{MAX_CELLS:.0e} cells")


class Reaction(typing.NamedTuple):
    """The force a boundary exerts on the material (N per metre depth; N of the whole silo
    in an axisymmetric scene, where Fy is the resultant and Fx the sum of the radial pushes,
    which cancel as vectors around the axis)."""
    Fx: float
    Fy: float
    # -F.n and F.t with the boundary's own outward normal n and tangent t at each point (at
    # each support node), summed: on a boundary of several straight pieces (both bin walls
    # of the full model) the pieces' normal forces add up instead of cancelling.
    F_normal: float  # the boundary's push on the material: compressive positive
    F_tangential: float  # along t, which points up the boundary (along +x where it is level)


def boundary_tangent(n):
    """The unit tangent (-n_y, n_x) of the outward normal n, turned to point up the boundary
    (along +x where it is level): the wall stations' tangent (SlipWall.station_values)."""
    up = ufl.conditional(ufl.gt(abs(n[0]), 1e-12), ufl.sign(n[0]), -ufl.sign(n[1]))
    return up * ufl.as_vector([-n[1], n[0]])


def check_mesh_names(scene, mesh_file: Path) -> dict:
    """Physical name -> facet tag for every boundary the scene names; SceneError if absent."""
    names = physical_names(mesh_file)
    ids = {}
    for name in scene.boundaries:
        if name not in names or names[name][0] != 1:
            lines = sorted(n for n, (dim, _) in names.items() if dim == 1)
            raise SceneError(f"boundaries.{name}",
                             f"the mesh {mesh_file.name} has no boundary named '{name}' "
                             f"(it has: {', '.join(lines) or 'none'})")
        ids[name] = names[name][1]
    return ids


class Problem:
    """Spaces, fields, boundaries and the compiled residual/Jacobian of one scene."""

    def __init__(self, scene, comm=MPI.COMM_WORLD, mesh_file: Path | None = None,
                 mesh=None, prune: bool = True):
        """`mesh`: (mesh, facet_tags) read from `mesh_file` already (a preceding scene's),
        so that both problems share one partition and their fields' layouts agree.
        `prune`: leave out what the scene does not need (pruning.py); False keeps every
        piece of the model, at zero where the scene's coefficient is zero."""
        self.scene, self.comm = scene, comm
        self.plan = pruning.plan(scene, prune)
        made = mesh_file is None and scene.mesh_path() is None  # a temporary gmsh file
        if mesh_file is None:
            mesh_file = prepare_mesh_file(scene) if comm.rank == 0 else None
            mesh_file = comm.bcast(mesh_file, root=0)
        self.mesh_file = Path(mesh_file)
        boundary_ids = check_mesh_names(scene, self.mesh_file)
        if mesh is None:
            mesh = compat.read_msh(self.mesh_file, comm)[::2]
        if made:  # read by every rank: the temporary folder this made goes
            comm.Barrier()
            if comm.rank == 0:
                shutil.rmtree(self.mesh_file.parent, ignore_errors=True)
        self.mesh, self.facet_tags = mesh
        if scene.geometry.axisymmetric:  # a mesh file's: a polygon's is checked by the scene
            x = self.mesh.geometry.x[:, 0]
            lowest = comm.allreduce(float(x.min(initial=np.inf)), op=MPI.MIN)
            span = comm.allreduce(float(np.abs(x).max(initial=0.0)), op=MPI.MAX)
            if lowest < -1e-9 * span:
                raise SceneError("geometry.model", "an axisymmetric section lies at x = r >= 0 "
                                 f"(x is the radius); the mesh reaches x = {lowest:g}")
        self.mesh.topology.create_connectivity(1, 2)
        self.return_map_seconds = 0.0
        self.predictor_scale = 1.0  # initial iterate of a step: predictor_scale * v^n
        self._load_rate = self._pending_load_rate = 0.0
        self._flux_forms = {}
        self._kinetic_form = None  # compiled on first use (dynamic scenes)
        self._reaction_parts = None  # built on the first reactions()
        self._continuation_forms = None  # built on the first continuation retry
        self._cfl_per_second = 0.0  # of v^n; at rest until a step is committed
        self._point_coordinates = None  # of the stress points, for checkpoints

        degree = scene.solver.degree
        V = compat.vector_space(self.mesh, degree)
        Q = compat.quadrature_space(self.mesh, forms.quadrature_degree(degree), 4)
        self.v = dolfinx.fem.Function(V, name="velocity")
        self.v_n = dolfinx.fem.Function(V)
        # v^(n-1) and the last step's dt, kept by commit for momentum_rate_vertical (a
        # scene with inertia only).
        self._v_before = dolfinx.fem.Function(V) if self.plan.needed("inertia") else None
        self._momentum_dt = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0))
        self._momentum_form = None
        # The step's predictor (set_time), to which the quasi-static step viscosity refers.
        self.v_predicted = None
        if scene.loading.quasi_static and self.plan.keeps("step_viscosity"):
            self.v_predicted = dolfinx.fem.Function(V)
        self.stress_n = dolfinx.fem.Function(Q, name="stress_history")
        # The solver's continuation retry (solver.StepSolver.solve_with_continuation).
        self.continuation_viscosity = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0))
        self.ctx = forms.FormContext(
            mesh=self.mesh, facet_tags=self.facet_tags, boundary_ids=boundary_ids,
            velocity_degree=degree, V=V, Q=Q, v=self.v, v_n=self.v_n,
            stress_n=self.stress_n,
            dt=dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(scene.time.dt)),
            inverse_dt=dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(1 / scene.time.dt)),
            time=dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0)),
            gravity=dolfinx.fem.Constant(self.mesh, np.zeros(2, dtype=PETSc.ScalarType)),
            E=scene.material.E, v_predicted=self.v_predicted,
            axisymmetric=scene.geometry.axisymmetric)

        # An Eulerian (dynamic) scene carries its stress history with the flow.
        self.convection = None
        if self.plan.keeps("stress_transport"):
            from .convection import StressConvection
            self.convection = StressConvection(self.mesh, Q, self.v_n, self.ctx.dt,
                                               forms.quadrature_degree(degree),
                                               radius=self.ctx.radius)
        self.material = forms.material_for(
            scene.material, self.ctx, scene.solver.tangent, self.convection,
            apex_floor=scene.loading.quasi_static, plan=self.plan,
            transport_weight=1.0 if self.plan.needed("stress_transport") else 0.0)
        self.boundaries = [make_boundary(name, spec, self.ctx, scene.solver.penalty, self.plan)
                           for name, spec in scene.boundaries.items()]
        self.bcs = [bc for b in self.boundaries for bc in b.dirichlet()]

        self.terms = forms.bulk_terms(self.ctx, self.material, scene, self.plan)
        for boundary in self.boundaries:
            self.terms.update(boundary.terms())
        residual = forms.residual(self.terms)
        self.residual_form = dolfinx.fem.form(residual)
        self.jacobian_form = dolfinx.fem.form(self._jacobian(residual, preconditioner=True))
        self.exact_jacobian = self._jacobian(residual, preconditioner=False)

    def _jacobian(self, residual, preconditioner: bool):
        """The residual's derivative in v. A returned stress is data to UFL, so the
        material adds its tangent's block; the factorised matrix's carries a floor."""
        trial = ufl.TrialFunction(self.ctx.V)
        jacobian = ufl.derivative(residual, self.v, trial)
        stress_jacobian = self.material.stress_jacobian(self.ctx, trial, preconditioner)
        return jacobian if stress_jacobian is None else jacobian + stress_jacobian

    def continuation_forms(self):
        """(residual, Jacobian) forms with the artificial viscosity term
        `continuation_viscosity grad v : grad w` of the solver's continuation retry;
        compiled on first use, since most runs never need them."""
        if self._continuation_forms is None:
            ctx = self.ctx
            term = self.continuation_viscosity * ctx.gradient_product(ctx.v, ctx.w) * ctx.dx
            residual = forms.residual(self.terms) + term
            self._continuation_forms = (dolfinx.fem.form(residual), dolfinx.fem.form(
                self._jacobian(residual, preconditioner=True)))
        return self._continuation_forms

    def jacobian_action_form(self, direction):
        """The Jacobian at the current iterate applied to the Function `direction`, as a
        linear form: the derivative of the residual in that direction."""
        return dolfinx.fem.form(ufl.action(self.exact_jacobian, direction))

    # --- time ----------------------------------------------------------------------------
    def set_time(self, t: float, dt: float) -> None:
        """Loads and prescribed data of the step that ends at t."""
        self.ctx.time.value = t
        self.ctx.dt.value = dt
        self.ctx.inverse_dt.value = 1.0 / dt
        loading = self.scene.loading
        self.ctx.gravity.value[:] = (0.0, -loading.gravity_at(t))
        # Quasi-static: the velocity is the response to the load's rate, so the step's
        # predictor is v^n scaled by this step's gravity rate over the last one's: v^n while
        # it ramps, zero in the first step after the ramp (the response stops with the load),
        # and v^n again while gravity holds (a motion driven by the boundaries goes on).
        # Dynamic: v^n, the paper's initial iterate.
        rate = (loading.gravity_at(t) - loading.gravity_at(t - dt)) / dt
        if loading.quasi_static:
            previous = self._load_rate
            self.predictor_scale = rate / previous if previous else 1.0
        if self.v_predicted is not None:  # the quasi-static step viscosity's
            self.v_predicted.x.array[:] = self.predictor_scale * self.v_n.x.array
        self._pending_load_rate = rate
        for boundary in self.boundaries:
            boundary.update(t)
        start = time.perf_counter()
        self.material.begin_step()
        self.return_map_seconds += time.perf_counter() - start

    def predictor(self, x) -> None:
        """Write the step's first iterate into the PETSc vector x (its owned entries): v^n
        scaled by `predictor_scale` (see set_time). A linear extrapolation from v^n and
        v^{n-1} was measured on the discharge: no retry less at dt = 0.005, one less at 0.01
        and 0.02, but 4.82 iterations a step instead of 4.53 at the default dt = 0.002."""
        owned = len(x.array_r)
        x.array_w[:] = self.predictor_scale * self.v_n.x.array[:owned]

    def before_residual(self) -> None:
        """Constitutive update on the current iterate (the trial state)."""
        start = time.perf_counter()
        self.material.update()
        self.return_map_seconds += time.perf_counter() - start

    def before_jacobian(self) -> None:
        start = time.perf_counter()
        self.material.update_tangent()
        self.return_map_seconds += time.perf_counter() - start

    def convection_cfl_per_second(self) -> float:
        """The stress convection's Courant number per second of step, at v^n (0: none).
        Measured once per committed step, in `commit`."""
        return self._cfl_per_second

    def _measure_cfl_per_second(self) -> float:
        if not self.plan.needed("stress_transport") or not self.convection.active:
            return 0.0  # a quasi-static scene has no convection to bound
        return self.convection.cfl() / float(self.ctx.dt.value)

    def mass_flux(self, name: str) -> float:
        """Outward mass flux rho v.n through a boundary part (kg/s per metre depth; of the
        whole silo in an axisymmetric scene: 2 pi r rho v.n)."""
        if name not in self.ctx.boundary_ids:
            return 0.0
        if name not in self._flux_forms:
            self._flux_forms[name] = dolfinx.fem.form(
                self.scene.material.rho * ufl.dot(self.v, self.ctx.normal) * self.ctx.ds(name))
        return self.ctx.around * self.comm.allreduce(
            dolfinx.fem.assemble_scalar(self._flux_forms[name]), op=MPI.SUM)

    def step_quantities(self) -> dict:
        """Per-step figures for history.csv, of the step just committed."""
        out = {"discharge_rate": self.mass_flux("outlet"), "inflow_rate": -self.mass_flux("top")}
        if self.plan.needed("inertia"):
            out["cfl"] = self._cfl_per_second * float(self.ctx.dt.value)
            out["kinetic_energy"] = self.kinetic_energy()
        return out

    def momentum_rate_vertical(self) -> float:
        """The fill's rate of vertical momentum in the last committed step (N/m, up
        positive): the integral of rho ((v^n - v^(n-1)) / dt + grad(v^n) v^n) . e_y, the
        inertia and convection terms of the residual tested with the constant e_y. The
        discrete momentum balance of the step is then reactions = weight + this (zero in a
        quasi-static scene, and before any step)."""
        if self._v_before is None or float(self._momentum_dt.value) == 0.0:
            return 0.0
        if self._momentum_form is None:
            # The residual's own terms, at the committed step: e_y for the test function,
            # v^n for the iterate, v^(n-1) for v^n.
            ctx = self.ctx
            e_y = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType((0.0, 1.0)))
            terms = self.terms["inertia"] + self.terms["momentum_convection"]
            self._momentum_form = dolfinx.fem.form(ufl.replace(terms, {
                ctx.w: e_y, ctx.v: self.v_n, ctx.v_n: self._v_before,
                ctx.inverse_dt: 1.0 / self._momentum_dt}))
        return self.ctx.around * self.comm.allreduce(
            dolfinx.fem.assemble_scalar(self._momentum_form), op=MPI.SUM)

    def kinetic_energy(self) -> float:
        """Of the committed velocity, J per metre depth (the whole silo's if axisymmetric;
        collective)."""
        if self._kinetic_form is None:
            v = self.v_n
            self._kinetic_form = dolfinx.fem.form(
                0.5 * self.scene.material.rho * ufl.dot(v, v) * self.ctx.dx)
        return self.ctx.around * self.comm.allreduce(
            dolfinx.fem.assemble_scalar(self._kinetic_form), op=MPI.SUM)

    def commit(self) -> None:
        """The converged step becomes history."""
        start = time.perf_counter()
        self.material.commit()
        self.return_map_seconds += time.perf_counter() - start
        for boundary in self.boundaries:
            boundary.commit()
        if self._v_before is not None:  # the step's acceleration, for momentum_rate
            self._v_before.x.array[:] = self.v_n.x.array
            self._momentum_dt.value = float(self.ctx.dt.value)
        self.v_n.x.array[:] = self.v.x.array
        self._load_rate = self._pending_load_rate
        self._cfl_per_second = self._measure_cfl_per_second()

    def load_state(self, other: "Problem") -> None:
        """Start at rest from `other`'s committed state (built on the same mesh object):
        its stress history, wall histories (normal gap, friction), plastic strain."""
        if other.mesh is not self.mesh:
            raise ValueError("load_state needs both problems on one mesh object")
        self.stress_n.x.array[:] = other.stress_n.x.array
        self.v.x.array[:] = 0.0
        self.v_n.x.array[:] = 0.0
        self._cfl_per_second = 0.0
        self.material.load_state(other.material)
        theirs = {b.name: b for b in other.boundaries}
        for boundary in self.boundaries:
            # A wall takes what it shares with theirs: a slip wall (a friction wall pruned
            # at mu_w = 0) a friction wall's normal gap, and the other way round.
            other_kind = type(theirs.get(boundary.name))
            if isinstance(boundary, other_kind) or issubclass(other_kind, type(boundary)):
                boundary.load_state(theirs[boundary.name].state())

    def state(self) -> tuple[dict, dict]:
        """Everything a committed step leaves behind, for a checkpoint: (name -> (values,
        coordinates, owned) with one row of values per point of this rank, ghosts included,
        the points' coordinates, and how many leading rows it owns; the scalars). Keyed by
        coordinates, a checkpoint does not depend on the partition."""
        V, Q = self.ctx.V, self.ctx.Q
        nodes = V.tabulate_dof_coordinates()[:, :2]
        owned_nodes = V.dofmap.index_map.size_local
        points = self._quadrature_point_coordinates()
        owned_points = Q.dofmap.index_map.size_local

        def on_nodes(values):
            return (np.array(values).reshape(len(nodes), -1), nodes, owned_nodes)

        def on_points(values):
            return (np.array(values).reshape(len(points), -1), points, owned_points)

        out = {"v_n": on_nodes(self.v_n.x.array), "stress_n": on_points(self.stress_n.x.array)}
        for name, function in self.material.output_fields().items():
            out[f"material/{name}"] = on_points(function.x.array)
        for boundary in self.boundaries:
            for name, values in boundary.state().items():
                values = np.array(values)
                if len(values) == len(nodes) * 2:
                    out[f"boundary/{boundary.name}/{name}"] = on_nodes(values)
                else:  # per owned wall node (e.g. which nodes slip)
                    out[f"boundary/{boundary.name}/{name}"] = (
                        values.reshape(-1, 1), nodes[boundary.nodes], len(boundary.nodes))
        scalars = {"load_rate": self._load_rate, "cfl_per_second": self._cfl_per_second,
                   "pruned": int(self.plan.prune)}
        return out, scalars

    def _quadrature_point_coordinates(self) -> np.ndarray:
        """(x, y) of this rank's quadrature points (ghost cells' included), in Q's order
        (computed once: the Expression's compilation is collective)."""
        if self._point_coordinates is None:
            expression = dolfinx.fem.Expression(ufl.SpatialCoordinate(self.mesh),
                                                self.material.points)
            self._point_coordinates = compat.quadrature_values(
                expression, self.material.scalar_space, components=2)
        return self._point_coordinates

    def restore(self, arrays: dict, scalars: dict) -> None:
        """The inverse of state(): `arrays` holds every local row (ghosts included). A
        state of the other pruning (--no-prune) holds other fields: refused."""
        if bool(scalars.get("pruned", 1)) != self.plan.prune:
            made = "without" if scalars.get("pruned", 1) else "with"
            raise SceneError("--no-prune", f"the checkpoint was made {made} --no-prune: "
                             "resume it the same way")

        def flat(name):
            return np.asarray(arrays[name]).ravel()
        self.v_n.x.array[:] = flat("v_n")
        self.v.x.array[:] = flat("v_n")
        self.stress_n.x.array[:] = flat("stress_n")
        for name, function in self.material.output_fields().items():
            function.x.array[:] = flat(f"material/{name}")
        for boundary in self.boundaries:
            prefix = f"boundary/{boundary.name}/"
            state = {k[len(prefix):]: np.asarray(v) for k, v in arrays.items()
                     if k.startswith(prefix)}
            for key, values in state.items():
                state[key] = values.ravel() if values.ndim > 1 and values.shape[1] > 1 \
                    else values.reshape(-1)
            if state:
                boundary.load_state(state)
        self._load_rate = float(scalars["load_rate"])
        self._cfl_per_second = float(scalars["cfl_per_second"])

    def apply_initial_velocity(self) -> None:
        """v = v^n = `initial.velocity` at t = 0; nothing if it is empty (at rest). Called
        after load_state, it replaces the preceding scene's rest velocity. Collective: a
        component that is not finite at some node is a SceneError on every rank."""
        components = self.scene.initial.velocity_expressions()
        if not components:
            return
        X = self.ctx.V.tabulate_dof_coordinates()
        error = None
        try:
            for component in components:
                component.check_finite("initial.velocity", x=X[:, 0], y=X[:, 1])
        except SceneError as err:
            error = err
        errors = [e for e in self.comm.allgather(error) if e is not None]
        if errors:
            raise errors[0]
        self.v_n.interpolate(lambda X: np.vstack([c.numpy(x=X[0], y=X[1])
                                                  for c in components]))
        self.v_n.x.scatter_forward()
        self.v.x.array[:] = self.v_n.x.array
        self.v.x.scatter_forward()
        self._cfl_per_second = self._measure_cfl_per_second()  # the first step's dt cap

    @contextlib.contextmanager
    def committed_state(self):
        """With dt = 0 every trial quantity (stress, wall tractions, residual) equals the
        committed one, so post-processing reads the converged state exactly."""
        dt, inverse = float(self.ctx.dt.value), float(self.ctx.inverse_dt.value)
        self.ctx.dt.value = 0.0
        self.ctx.inverse_dt.value = 0.0  # v = v^n: no inertia left either
        # After a commit v is v^n already; after a failed step it holds the last iterate,
        # which the viscous and convection terms (and the written velocity) must not see.
        self.v.x.array[:] = self.v_n.x.array
        self.material.show_committed()
        try:
            yield self
        finally:
            self.ctx.dt.value = dt
            self.ctx.inverse_dt.value = inverse

    # --- integral checks (of the committed state: call inside committed_state()) ---------
    def assemble_total(self, integrand) -> float:
        return self.comm.allreduce(
            dolfinx.fem.assemble_scalar(dolfinx.fem.form(integrand)), op=MPI.SUM)

    @property
    def walls(self):
        return [b for b in self.boundaries if b.reports_wall_pressure]

    def weight(self) -> float:
        """The fill's weight per metre depth at the current gravity (N/m; N of the whole
        silo if axisymmetric)."""
        g = -float(self.ctx.gravity.value[1])
        return self.ctx.around * self.assemble_total(self.scene.material.rho * g * self.ctx.dx)

    def _assembled_rows(self, form) -> np.ndarray:
        """The owned nodes' rows (one per node, [x, y]) of an assembled linear form."""
        vec = dolfinx.fem.petsc.assemble_vector(form)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        rows = vec.array_r.reshape(-1, 2).copy()
        vec.destroy()
        return rows

    def _build_reaction_parts(self) -> list:
        """Per boundary, what its reaction is made of (compiled once):
        ("support", nodes, normals, tangents): a Dirichlet boundary, whose force on each
        owned support node is that node's residual row, with the boundary's unit frame there;
        ("traction", forms): a wall or loaded boundary, the integrals of its traction (the
        one the residual uses) along x, y, -n and t; ("free",): nothing to integrate."""
        ctx = self.ctx
        n = ctx.normal
        t = boundary_tangent(n)
        parts = []
        for boundary in self.boundaries:
            ds = ctx.ds(boundary.name)
            nodes = getattr(boundary, "support_nodes", None)
            if nodes is not None:
                frame = []
                for direction in (n, t):  # geometry: unweighted (an axis node has r = 0)
                    rows = self._assembled_rows(dolfinx.fem.form(
                        ufl.dot(direction, ctx.w) * ctx.ds(boundary.name, weighted=False)))[nodes]
                    frame.append(rows / np.linalg.norm(rows, axis=1)[:, None])
                parts.append(("support", nodes, *frame))
            elif not boundary.terms():
                parts.append(("free",))
            else:
                traction = boundary.traction()
                directions = (ufl.as_vector([1.0, 0.0]), ufl.as_vector([0.0, 1.0]), -n, t)
                parts.append(("traction", [dolfinx.fem.form(ufl.dot(traction, d) * ds)
                                           for d in directions]))
        return parts

    def reactions(self) -> dict[str, Reaction]:
        """The force each boundary exerts on the material, by name (see `Reaction`).
        Collective; of the committed state inside committed_state()."""
        if self._reaction_parts is None:
            self._reaction_parts = self._build_reaction_parts()
        local = np.zeros((len(self.boundaries), 4))
        rows = None
        for i, part in enumerate(self._reaction_parts):
            if part[0] == "traction":
                local[i] = [dolfinx.fem.assemble_scalar(form) for form in part[1]]
            elif part[0] == "support":
                # The residual without the Dirichlet rows is the support force on each dof.
                if rows is None:
                    rows = self._assembled_rows(self.residual_form)
                _, nodes, normals, tangents = part
                force = rows[nodes]
                local[i] = [*force.sum(axis=0), -np.sum(force * normals),
                            np.sum(force * tangents)]
        total = self.ctx.around * self.comm.allreduce(local, op=MPI.SUM)
        return {b.name: Reaction(*map(float, total[i])) for i, b in enumerate(self.boundaries)}

    def vertical_reactions(self) -> dict:
        """Vertical force (N/m, up positive) that each boundary exerts on the fill."""
        return {name: reaction.Fy for name, reaction in self.reactions().items()}

    def term_names(self) -> list[str]:
        return list(self.terms)

    def held_functions(self) -> dict:
        """Every dolfinx Function the problem holds (its own, its material's, boundaries'
        and stress transport's), by owner and attribute: what the run stores."""
        owners = {"problem": self, "material": self.material, "convection": self.convection,
                  **{f"boundary {b.name}": b for b in self.boundaries}}
        held, seen = {}, set()
        for owner, obj in owners.items():
            for attribute, value in (vars(obj).items() if obj is not None else ()):
                # Each once: the stress transport's velocity is v^n itself.
                if isinstance(value, dolfinx.fem.Function) and id(value) not in seen:
                    seen.add(id(value))
                    held[f"{owner}.{attribute}"] = value
        return held

    def footprint(self) -> dict:
        """What this problem assembles and stores, counted over all ranks: its named terms,
        the size of its residual and Jacobian integrands (UFL nodes: the work per
        quadrature point the kernels do), the values its functions hold, and whether it
        runs a return map. `tests/test_pruning.py` compares pruned with kept."""
        from ufl.algorithms import expand_derivatives
        from ufl.corealg.traversal import unique_pre_traversal

        def nodes(form):
            return sum(len(list(unique_pre_traversal(i.integrand()))) for i in form.integrals())
        residual = forms.residual(self.terms)
        stored = 0
        for function in self.held_functions().values():
            index_map = function.function_space.dofmap.index_map
            stored += index_map.size_global * function.function_space.dofmap.index_map_bs
        return {"terms": len(self.terms), "residual_nodes": nodes(residual),
                "jacobian_nodes": nodes(expand_derivatives(
                    self._jacobian(residual, preconditioner=True))),
                "stored_values": stored, "return_map": self.material.needs_return_map,
                "stress_transport": self.convection is not None}

    @property
    def dofs(self) -> int:
        index_map = self.ctx.V.dofmap.index_map
        return index_map.size_global * self.ctx.V.dofmap.index_map_bs


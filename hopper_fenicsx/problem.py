"""The set-up pipeline of a run: mesh -> spaces and fields -> boundaries -> named terms -> forms.

`Problem` holds everything a time step needs and nothing about how the steps are driven
(that is `solver.py`) or written (that is `io.py`).
"""
from __future__ import annotations

import contextlib
import time
import importlib.util
import tempfile
from pathlib import Path

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from . import compat, forms
from .boundaries import make_boundary
from .errors import SceneError
from .geometry import physical_names, write_msh


def prepare_mesh_file(scene, workdir: Path | None = None) -> Path:
    """The .msh to read: a stored or user mesh, or one gmsh writes now (rank 0 only)."""
    path = scene.mesh_path()
    if path is not None:
        if not path.exists():
            raise SceneError("mesh.file", f"no mesh file {path}")
        return path
    target = Path(workdir or tempfile.mkdtemp(prefix="hopper-mesh-")) / "mesh.msh"
    if scene.mesh.script:
        _mesh_from_script(Path(scene.base_dir) / scene.mesh.script, target)
    else:
        write_msh(scene.geometry, target)
    return target


def _mesh_from_script(script: Path, target: Path) -> None:
    if not script.exists():
        raise SceneError("mesh.script", f"no script {script}")
    spec = importlib.util.spec_from_file_location("hopper_mesh_script", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    if not hasattr(module, "build_model"):
        raise SceneError("mesh.script", f"{script} defines no build_model()")
    import gmsh
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        module.build_model()
        gmsh.model.mesh.generate(2)
        gmsh.write(str(target))
    finally:
        gmsh.finalize()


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
                 mesh=None):
        """`mesh`: (mesh, facet_tags) read from `mesh_file` already (a preceding scene's),
        so that both problems share one partition and their fields' layouts agree."""
        self.scene, self.comm = scene, comm
        if mesh_file is None:
            mesh_file = prepare_mesh_file(scene) if comm.rank == 0 else None
            mesh_file = comm.bcast(mesh_file, root=0)
        self.mesh_file = Path(mesh_file)
        boundary_ids = check_mesh_names(scene, self.mesh_file)
        if mesh is None:
            mesh = compat.read_msh(self.mesh_file, comm)[::2]
        self.mesh, self.facet_tags = mesh
        self.mesh.topology.create_connectivity(1, 2)
        self.return_map_seconds = 0.0
        self.predictor_scale = 1.0  # initial iterate of a step: predictor_scale * v^n
        self._load_rate = self._pending_load_rate = 0.0
        self._flux_forms = {}
        self._cfl_per_second = 0.0  # of v^n; at rest until a step is committed

        degree = scene.solver.degree
        V = compat.vector_space(self.mesh, degree)
        Q = compat.quadrature_space(self.mesh, forms.quadrature_degree(degree), 4)
        self.v = dolfinx.fem.Function(V, name="velocity")
        self.v_n = dolfinx.fem.Function(V)
        self.u = dolfinx.fem.Function(V, name="displacement")
        self.stress_n = dolfinx.fem.Function(Q, name="stress_history")
        self.ctx = forms.FormContext(
            mesh=self.mesh, facet_tags=self.facet_tags, boundary_ids=boundary_ids,
            velocity_degree=degree, V=V, Q=Q, v=self.v, v_n=self.v_n, u=self.u,
            stress_n=self.stress_n,
            dt=dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(scene.time.dt)),
            inverse_dt=dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(1 / scene.time.dt)),
            time=dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0)),
            gravity=dolfinx.fem.Constant(self.mesh, np.zeros(2, dtype=PETSc.ScalarType)),
            E=scene.material.E)

        # An Eulerian (dynamic) scene carries its stress history with the flow.
        self.convection = None
        if not scene.loading.quasi_static:
            from .convection import StressConvection
            self.convection = StressConvection(self.mesh, Q, self.v_n, self.ctx.dt,
                                               forms.quadrature_degree(degree))
        self.material = forms.material_for(scene.material, self.ctx, scene.solver.tangent,
                                           self.convection)
        self.boundaries = [make_boundary(name, spec, self.ctx, scene.solver.penalty)
                           for name, spec in scene.boundaries.items()]
        self.bcs = [bc for b in self.boundaries for bc in b.dirichlet()]

        self.terms = forms.bulk_terms(self.ctx, self.material, scene)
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
        # Quasi-static: the velocity is the load's rate of response, so the step's predictor
        # is v^n scaled by this step's load rate over the last one's (zero once the load
        # holds, v^n while it ramps). Dynamic: v^n, the paper's initial iterate.
        rate = (loading.gravity_at(t) - loading.gravity_at(t - dt)) / dt
        if loading.quasi_static:
            previous = self._load_rate
            self.predictor_scale = rate / previous if previous else 0.0
        self._pending_load_rate = rate
        for boundary in self.boundaries:
            boundary.update(t)
        start = time.perf_counter()
        self.material.begin_step()
        self.return_map_seconds += time.perf_counter() - start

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
        if self.convection is None or not self.convection.active:
            return 0.0
        return self.convection.cfl() / float(self.ctx.dt.value)

    def mass_flux(self, name: str) -> float:
        """Outward mass flux rho v.n through a boundary part (kg/s per metre depth)."""
        if name not in self.ctx.boundary_ids:
            return 0.0
        if name not in self._flux_forms:
            self._flux_forms[name] = dolfinx.fem.form(
                self.scene.material.rho * ufl.dot(self.v, self.ctx.normal) * self.ctx.ds(name))
        return self.comm.allreduce(dolfinx.fem.assemble_scalar(self._flux_forms[name]),
                                   op=MPI.SUM)

    def step_quantities(self) -> dict:
        """Per-step figures for history.csv, of the step just committed."""
        out = {"discharge_rate": self.mass_flux("outlet"), "inflow_rate": -self.mass_flux("top")}
        if self.convection is not None:
            out["cfl"] = self._cfl_per_second * float(self.ctx.dt.value)
        return out

    def commit(self) -> None:
        """The converged step becomes history (the order matters: u last)."""
        start = time.perf_counter()
        self.material.commit()
        self.return_map_seconds += time.perf_counter() - start
        for boundary in self.boundaries:
            boundary.commit()
        dt = float(self.ctx.dt.value)
        self.u.x.array[:] += dt * self.v.x.array
        self.v_n.x.array[:] = self.v.x.array
        self._load_rate = self._pending_load_rate
        self._cfl_per_second = self._measure_cfl_per_second()

    def load_state(self, other: "Problem") -> None:
        """Start at rest from `other`'s committed state (built on the same mesh object):
        its stress history, wall histories, accumulated wall displacement, plastic strain."""
        if other.mesh is not self.mesh:
            raise ValueError("load_state needs both problems on one mesh object")
        self.stress_n.x.array[:] = other.stress_n.x.array
        self.u.x.array[:] = other.u.x.array
        self.v.x.array[:] = 0.0
        self.v_n.x.array[:] = 0.0
        self._cfl_per_second = 0.0
        self.material.load_state(other.material)
        theirs = {b.name: b for b in other.boundaries}
        for boundary in self.boundaries:
            if boundary.name in theirs and type(theirs[boundary.name]) is type(boundary):
                boundary.load_state(theirs[boundary.name].state())

    @contextlib.contextmanager
    def committed_state(self):
        """With dt = 0 every trial quantity (stress, wall tractions, residual) equals the
        committed one, so post-processing reads the converged state exactly."""
        dt, inverse = float(self.ctx.dt.value), float(self.ctx.inverse_dt.value)
        self.ctx.dt.value = 0.0
        self.ctx.inverse_dt.value = 0.0  # v = v^n after a commit: no inertia left either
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
        """The fill's weight per metre depth at the current gravity (N/m)."""
        g = -float(self.ctx.gravity.value[1])
        return self.assemble_total(self.scene.material.rho * g * self.ctx.dx)

    def vertical_reactions(self) -> dict:
        """Vertical force (N/m, up positive) that each boundary exerts on the fill."""
        e_y = ufl.as_vector([0.0, 1.0])
        forces = {}
        for boundary in self.boundaries:
            traction = boundary.traction()
            if traction is not None:
                forces[boundary.name] = self.assemble_total(
                    ufl.dot(traction, e_y) * self.ctx.ds(boundary.name))
        # Supports: the residual without the Dirichlet rows is the support force on each dof.
        b = dolfinx.fem.petsc.assemble_vector(self.residual_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        rows = b.array_r.reshape(-1, 2)
        for boundary in self.boundaries:
            nodes = getattr(boundary, "support_nodes", None)
            if nodes is not None:
                forces[boundary.name] = self.comm.allreduce(float(np.sum(rows[nodes, 1])),
                                                            op=MPI.SUM)
        b.destroy()
        return forces

    def term_names(self) -> list[str]:
        return list(self.terms)

    @property
    def dofs(self) -> int:
        index_map = self.ctx.V.dofmap.index_map
        return index_map.size_global * self.ctx.V.dofmap.index_map_bs


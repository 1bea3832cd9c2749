"""A scene's problem: spaces and fields on its mesh, boundaries, named terms, the compiled
residual and Jacobian, and the hooks a time step calls (set_time, predictor, the
constitutive updates, commit).

`Problem` holds everything a time step needs and nothing about how the steps are driven
(`numerics`) or written (`outputs`). Its mesh comes from `mesh.files`; what its
committed state measures (reactions, weight, fluxes, wall stations) is `model.measures`;
its committed state for a checkpoint or the next scene, and its initial velocity, are
`model.state`; what it assembles and stores, `model.footprint`.
"""
from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path

import dolfinx.fem
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from hopper_fenicsx.mesh import files
from hopper_fenicsx.model import forms, pruning
from hopper_fenicsx.model.boundaries import make_boundary
from hopper_fenicsx.model.measures import Measures
from hopper_fenicsx.model.time_scheme import Levels, step_weights
from hopper_fenicsx.platform import compat
from hopper_fenicsx.scene.geometry import OUTLET, TOP


@dataclasses.dataclass(frozen=True)
class StepForms:
    """The compiled forms a step assembles: its residual, the Jacobian (the matrix with the
    tangent floor), and the multigrid's preconditioning matrix (None: the Jacobian)."""
    residual: object
    jacobian: object
    preconditioner: object = None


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
        self.mesh_file, boundary_ids, self.mesh, self.facet_tags = files.read(
            scene, comm, mesh_file, mesh)
        self.return_map_seconds = 0.0
        self.predictor_scale = 1.0  # initial iterate of a step: predictor_scale * v^n
        self.load_rate = self._pending_load_rate = 0.0  # gravity's, of the last step
        self._continuation_forms = None  # built on the first continuation retry
        self.cfl_per_second = 0.0  # of v^n; at rest until a step is committed
        self.measures = Measures(self)

        degree = scene.solver.degree
        V = compat.vector_space(self.mesh, degree)
        Q = compat.quadrature_space(self.mesh, forms.quadrature_degree(degree),
                                    forms.stress_components(self.mesh.geometry.dim))
        self.v = dolfinx.fem.Function(V, name="velocity")
        # The scene's solver with "auto" resolved for this mesh: what the step solver and
        # the preconditioner's form below go by.
        self.solver = scene.solver.resolved(
            self.mesh.geometry.dim, V.dofmap.index_map.size_global * V.dofmap.index_map_bs)
        self.v_n = dolfinx.fem.Function(V)
        # The last step's base velocity and dt_eff (backward Euler: v^(n-1) and dt), kept by
        # commit for measures.momentum_rate_vertical (a scene with inertia only).
        self._v_before = dolfinx.fem.Function(V) if self.plan.needed("inertia") else None
        self._momentum_dt = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0))
        # The step's predictor (set_time), to which the quasi-static step viscosity refers.
        self.v_predicted = None
        if scene.loading.quasi_static and self.plan.keeps("step_viscosity"):
            self.v_predicted = dolfinx.fem.Function(V)
        self.stress_n = dolfinx.fem.Function(Q, name="stress_history")
        # The time scheme's levels of the velocity and the stress (the walls keep their
        # own): a step reads their bases; dt_previous = 0 until a step is committed.
        two_levels = scene.time.scheme != "backward_euler"
        self._velocity_levels = Levels(self.v_n, two_levels, "v_n")
        self._stress_levels = Levels(self.stress_n, two_levels, "stress_n")
        self.dt_previous = 0.0
        self._step_dt = scene.time.dt  # the true length of the step being made
        # The solver's continuation retry (step.StepSolver.solve_with_continuation).
        self.continuation_viscosity = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0))
        self.friction_smoothing = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0))
        self.ctx = forms.FormContext(
            mesh=self.mesh, facet_tags=self.facet_tags, boundary_ids=boundary_ids,
            velocity_degree=degree, V=V, Q=Q, v=self.v, v_n=self.v_n,
            stress_n=self.stress_n,
            dt=dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(scene.time.dt)),
            inverse_dt=dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(1 / scene.time.dt)),
            time=dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0)),
            gravity=dolfinx.fem.Constant(self.mesh, np.zeros(self.mesh.geometry.dim,
                                                             dtype=PETSc.ScalarType)),
            E=scene.material.E, v_predicted=self.v_predicted,
            axisymmetric=scene.geometry.axisymmetric,
            v_base=self._velocity_levels.base, stress_base=self._stress_levels.base,
            friction_smoothing=self.friction_smoothing,
            v_frozen=dolfinx.fem.Function(V) if self.solver.linear == "amg" else None,
            volumetric=self.solver.volumetric)

        # An Eulerian (dynamic) scene carries its stress history with the flow.
        self.convection = None
        if self.plan.keeps("stress_transport"):
            from hopper_fenicsx.model.convection import StressConvection
            self.convection = StressConvection(self.mesh, Q, self.v_n, self.ctx.dt,
                                               forms.quadrature_degree(degree),
                                               radius=self.ctx.radius)
        self.material = forms.material_for(
            scene.material, self.ctx, scene.solver.tangent, self.convection,
            apex_floor=scene.loading.quasi_static, plan=self.plan,
            transport_weight=1.0 if self.plan.needed("stress_transport") else 0.0)
        self.boundaries = [make_boundary(name, spec, self.ctx, scene.solver.penalty, self.plan,
                                         self.solver.stick_penalty)
                           for name, spec in scene.boundaries.items()]
        self.bcs = [bc for b in self.boundaries for bc in b.dirichlet()]
        # B-bar's cell-mean block of the Jacobian (a material with a return map only: the
        # elastic material's stress is UFL in v and sees each point's own strain).
        self.volumetric = None
        if getattr(self.material, "cell_mean", False):
            from hopper_fenicsx.model.volumetric import CellMeanVolumetric
            self.volumetric = CellMeanVolumetric(self.ctx, self.material.tangent,
                                                 self.material.components, self.bcs)
        self.levels = [self._velocity_levels, self._stress_levels,
                       *(level for b in self.boundaries for level in b.levels())]

        bulk = forms.bulk_terms(self.ctx, self.material, scene, self.plan)
        self.terms = dict(bulk)
        for boundary in self.boundaries:
            self.terms.update(boundary.terms())
        # The multigrid's preconditioning matrix: the Jacobian of the boundaries' own
        # preconditioner terms (Boundary.preconditioner_terms); None: the Jacobian itself.
        self._preconditioner_terms = None
        if self.ctx.v_frozen is not None:
            self._preconditioner_terms = dict(bulk)
            for boundary in self.boundaries:
                self._preconditioner_terms.update(boundary.preconditioner_terms())
        residual = forms.residual(self.terms)
        self.forms = self._compile(residual, self._preconditioner_terms)
        self.exact_jacobian = self.jacobian(residual, preconditioner=False)

    def _compile(self, residual, preconditioner_terms, extra=None) -> StepForms:
        """The step's compiled forms for `residual`; `extra`: a term added to both it and
        the preconditioner's residual (the continuation's viscosity)."""
        preconditioner = None
        if preconditioner_terms is not None:
            other = forms.residual(preconditioner_terms)
            other = other if extra is None else other + extra
            preconditioner = dolfinx.fem.form(self.jacobian(other, preconditioner=True))
        return StepForms(dolfinx.fem.form(residual),
                         dolfinx.fem.form(self.jacobian(residual, preconditioner=True)),
                         preconditioner)

    @property
    def residual_form(self):
        return self.forms.residual

    @property
    def jacobian_form(self):
        return self.forms.jacobian

    def jacobian(self, residual, preconditioner: bool):
        """The residual's derivative in v. A returned stress is data to UFL, so the
        material adds its tangent's block; the factorised matrix's carries a floor."""
        trial = ufl.TrialFunction(self.ctx.V)
        jacobian = ufl.derivative(residual, self.v, trial)
        stress_jacobian = self.material.stress_jacobian(self.ctx, trial, preconditioner)
        return jacobian if stress_jacobian is None else jacobian + stress_jacobian

    def continuation_forms(self) -> StepForms:
        """The step's forms with the artificial viscosity term
        `continuation_viscosity grad v : grad w` of the solver's continuation retry;
        compiled on first use, since most runs never need them."""
        if self._continuation_forms is None:
            ctx = self.ctx
            term = self.continuation_viscosity * ctx.gradient_product(ctx.v, ctx.w) * ctx.dx
            self._continuation_forms = self._compile(forms.residual(self.terms) + term,
                                                     self._preconditioner_terms, term)
        return self._continuation_forms

    def jacobian_action_form(self, direction):
        """The Jacobian at the current iterate applied to the Function `direction`, as a
        linear form: the derivative of the residual in that direction."""
        return dolfinx.fem.form(ufl.action(self.exact_jacobian, direction))

    # --- time ----------------------------------------------------------------------------
    def set_time(self, t: float, dt: float) -> None:
        """Loads and prescribed data of the step that ends at t, and the scheme's base
        and step length (model.time_scheme) for a step of length dt."""
        weights = step_weights(self.scene.time.scheme, dt, self.dt_previous)
        self._step_dt = dt
        self.ctx.time.value = t
        self.ctx.dt.value = weights.dt_eff
        self.ctx.inverse_dt.value = 1.0 / weights.dt_eff
        for level in self.levels:
            level.begin(weights)
        loading = self.scene.loading
        self.ctx.gravity.value[:] = 0.0
        self.ctx.gravity.value[-1] = -loading.gravity_at(t)  # along -y in a section, -z in 3-D
        # Quasi-static: the velocity is the response to the load's rate, so the step's
        # predictor is v^n scaled by this step's gravity rate over the last one's: v^n while
        # it ramps, zero in the first step after the ramp (the response stops with the load),
        # and v^n again while gravity holds (a motion driven by the boundaries goes on).
        # Dynamic: v^n, the paper's initial iterate.
        rate = (loading.gravity_at(t) - loading.gravity_at(t - dt)) / dt
        if loading.quasi_static:
            previous = self.load_rate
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
        scaled by `predictor_scale` (see set_time; docs/performance.md: why not a linear
        extrapolation)."""
        owned = len(x.array_r)
        x.array_w[:] = self.predictor_scale * self.v_n.x.array[:owned]

    def before_residual(self) -> None:
        """Constitutive update on the current iterate (the trial state)."""
        start = time.perf_counter()
        self.material.update()
        self.return_map_seconds += time.perf_counter() - start

    def before_jacobian(self) -> None:
        start = time.perf_counter()
        if self.ctx.v_frozen is not None:
            self.ctx.v_frozen.x.array[:] = self.v.x.array
        self.material.update_tangent()
        if self.volumetric is not None:
            self.volumetric.update()
        self.return_map_seconds += time.perf_counter() - start

    def convection_cfl_per_second(self) -> float:
        """The stress convection's Courant number per second of step, at v^n (0: none).
        Measured once per committed step, in `commit`."""
        return self.cfl_per_second

    def measure_cfl_per_second(self) -> float:
        """The stress convection's Courant number per second at v^n, measured now."""
        if not self.plan.needed("stress_transport") or not self.convection.active:
            return 0.0  # a quasi-static scene has no convection to bound
        return self.convection.cfl() / float(self.ctx.dt.value)

    def step_quantities(self) -> dict:
        """Per-step figures for history.csv, of the step just committed."""
        measures = self.measures
        role = self.scene.boundary_with_role  # the outlet's and the top's, whatever their names
        out = {"discharge_rate": measures.mass_flux(role(OUTLET)),
               "inflow_rate": -measures.mass_flux(role(TOP))}
        if self.plan.needed("inertia"):
            out["cfl"] = self.cfl_per_second * float(self.ctx.dt.value)
            out["kinetic_energy"] = measures.kinetic_energy()
        return out

    def commit(self) -> None:
        """The converged step becomes history."""
        for level in self.levels:
            level.keep()
        start = time.perf_counter()
        self.material.commit()
        self.return_map_seconds += time.perf_counter() - start
        for boundary in self.boundaries:
            boundary.commit()
        if self._v_before is not None:  # the step's acceleration, for the momentum rate
            self._v_before.x.array[:] = self._velocity_levels.base.x.array
            self._momentum_dt.value = float(self.ctx.dt.value)
        self.v_n.x.array[:] = self.v.x.array
        self.dt_previous = self._step_dt
        self.load_rate = self._pending_load_rate
        self.cfl_per_second = self.measure_cfl_per_second()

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
        for level in self.levels:
            level.show_committed()
        self.material.show_committed()
        try:
            yield self
        finally:
            self.ctx.dt.value = dt
            self.ctx.inverse_dt.value = inverse

    # --- of the built problem -------------------------------------------------------------
    def assemble_total(self, integrand) -> float:
        return self.comm.allreduce(
            dolfinx.fem.assemble_scalar(dolfinx.fem.form(integrand)), op=MPI.SUM)

    @property
    def walls(self):
        return [b for b in self.boundaries if b.reports_wall_pressure]

    def term_names(self) -> list[str]:
        return list(self.terms)

    @property
    def dofs(self) -> int:
        index_map = self.ctx.V.dofmap.index_map
        return index_map.size_global * self.ctx.V.dofmap.index_map_bs

"""The weak form as a dictionary of named terms, each present only if the scene needs it.

Sign and storage conventions (shared with `material.py`):
- tension positive; a stress state is stored per quadrature point as the 4-vector
  [xx, yy, zz, xy] (plane strain: zz is a real component of the state);
- the unknown is the velocity v; over a step dt the strain increment is dt * sym grad v;
- an axisymmetric scene (geometry.model = "axisymmetric") reads x as the radius r and y as
  the height z of a meridian section: the third component is then the hoop one (strain
  rate v_r / r), and every integral carries the weight r (FormContext's measures): an
  assembled integral is per radian of the circumference, and the totals a run reports are
  that times FormContext.around (2 pi).

The residual of a step is `F(v; w) = sum(terms.values())`; its Jacobian is derived from the
same sum, so a term that is absent from the dictionary is absent from both.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import dolfinx.fem
import numpy as np
import ufl
from petsc4py import PETSc

from hopper_fenicsx.platform import compat


def quadrature_degree(velocity_degree: int) -> int:
    """The one quadrature degree of the cell integrals and of the stress history.

    The stress of a P_k velocity is a polynomial of degree k - 1 in an elastic cell, so the
    stress-divergence term is integrated exactly with degree 2(k - 1).
    """
    return max(1, 2 * (velocity_degree - 1))


def facet_quadrature_metadata(velocity_degree: int) -> dict:
    """Boundary integrals use the Gauss-Lobatto rule whose points are the P_k nodes of the
    facet (Simpson for P2, trapezoid for P1).

    The wall's friction return then happens exactly at the nodes where its history is stored
    and its stations are reported, so a converged state committed as history is still in
    equilibrium (a Gauss rule would re-project the history and leave a residual at corners).
    The rule is exact to degree 2k - 1, enough for a P_k traction times a constant.
    """
    return {"quadrature_rule": "GLL", "quadrature_degree": 2 * velocity_degree - 1}


def as_tensor2(s):
    """The in-plane 2x2 tensor of a stress 4-vector [xx, yy, zz, xy]."""
    return ufl.as_tensor([[s[0], s[3]], [s[3], s[1]]])


def strain_vector(v, radius=None):
    """sym grad v as the 4-vector [xx, yy, zz, xy] (tensor shear): zz = 0 in plane strain,
    the hoop strain v_r / r given the `radius` of an axisymmetric section."""
    e = ufl.sym(ufl.grad(v))
    return ufl.as_vector([e[0, 0], e[1, 1], 0.0 if radius is None else v[0] / radius, e[0, 1]])


def stress_power(s, w, radius=None):
    """The virtual power density s : d(w) of a stress 4-vector: the in-plane part, plus the
    hoop stress times the hoop strain w_r / r in an axisymmetric section."""
    power = ufl.inner(as_tensor2(s), ufl.grad(w))
    return power if radius is None else power + s[2] * w[0] / radius


def gradient_product(a, w, radius=None):
    """grad a : grad w of the dashpots and the continuation viscosity, with the hoop part
    a_r w_r / r^2 of the vector gradient in an axisymmetric section (so that it resists a
    radial motion as it does any other)."""
    product = ufl.inner(ufl.grad(a), ufl.grad(w))
    return product if radius is None else product + a[0] * w[0] / radius ** 2


def elastic_stress_increment(strain, lmbda, shear_modulus):
    """Isotropic Hooke's law on a plane-strain 4-vector strain increment."""
    volumetric = strain[0] + strain[1] + strain[2]
    return ufl.as_vector([lmbda * volumetric + 2 * shear_modulus * strain[i] for i in range(3)]
                         + [2 * shear_modulus * strain[3]])


def lame_parameters(E: float, nu: float) -> tuple[float, float]:
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


@dataclass
class FormContext:
    """What a term needs to write itself: the mesh, the fields, the measures, the constants."""
    mesh: object
    facet_tags: object
    boundary_ids: dict  # physical name -> facet tag
    velocity_degree: int
    V: object  # velocity space
    Q: object  # stress-history quadrature space (4 values per point)
    v: object  # unknown velocity (the current iterate)
    v_n: object  # committed velocity of the last step
    stress_n: object  # committed stress history
    dt: object  # Constant
    inverse_dt: object  # Constant 1/dt (0 while post-processing a committed state)
    time: object  # Constant: the end time of the current step
    gravity: object  # Constant vector (m/s2)
    E: float
    # The step's predicted velocity (Problem.set_time: v^n scaled by the load's rate), to
    # which the step viscosity refers; None: v^n.
    v_predicted: object = None
    axisymmetric: bool = False  # x is the radius of a meridian section (see the module)

    @property
    def w(self):
        return ufl.TestFunction(self.V)

    @property
    def around(self) -> float:
        """What a total (a force, a flux, an energy) is of: the integrals give it per metre
        of depth in a plane scene, per radian in an axisymmetric one, whose totals are of
        the whole silo, 2 pi radians around. The solver's own scales stay per radian."""
        return 2 * np.pi if self.axisymmetric else 1.0

    @property
    def radius(self):
        """r of an axisymmetric section (UFL); None in a plane scene."""
        return ufl.SpatialCoordinate(self.mesh)[0] if self.axisymmetric else None

    def strain_vector(self, v):
        return strain_vector(v, self.radius)

    def stress_power(self, s, w):
        return stress_power(s, w, self.radius)

    def gradient_product(self, a, w):
        return gradient_product(a, w, self.radius)

    @property
    def dx(self):
        degree = quadrature_degree(self.velocity_degree)
        return self._weighted(ufl.Measure(
            "dx", domain=self.mesh,
            metadata={"quadrature_degree": degree, "quadrature_scheme": "default"}))

    def ds(self, name: str, weighted: bool = True):
        """The named boundary's measure; `weighted=False`: without r, for its geometry
        (length, normal), which an axis at r = 0 has too."""
        measure = ufl.Measure("ds", domain=self.mesh, subdomain_data=self.facet_tags,
                              metadata=facet_quadrature_metadata(self.velocity_degree))
        measure = measure(self.boundary_ids[name])
        return self._weighted(measure) if weighted else measure

    def _weighted(self, measure):
        return measure if self.radius is None else RadialMeasure(measure, self.radius)

    @property
    def normal(self):
        return ufl.FacetNormal(self.mesh)

    def constant(self, value):
        return dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(value))


class RadialMeasure:
    """A UFL measure whose integrals carry the weight r: `f * RadialMeasure(dx, r)` is
    `f * r * dx`. The terms are written once, `integrand * ctx.dx`, for the plane and the
    axisymmetric scene alike; the weight lives here only."""

    def __init__(self, measure, radius):
        self.measure, self.radius = measure, radius

    def __rmul__(self, integrand):
        return (integrand * self.radius) * self.measure


def start_of_step(history: np.ndarray, grad_v_n: np.ndarray, dt: float, convection,
                  weight: float = 1.0):
    """s* = s^n - dt v^n.grad s^n + dt (w^n s^n - s^n w^n), explicit (the paper's r_n, tau).

    Both terms belong to the Eulerian description of a flowing (dynamic) scene, which passes
    its `convection` (the upwind step of `convection.py`); the Jaumann rotation uses the spin
    of v^n. A quasi-static fill is a small-displacement problem: it keeps s* = s^n, since
    rotating by the last step's spin would load a body that is at rest; it does none of this
    work (pruning.py), or with prune=False does it and weighs it by `weight` = 0.
    """
    from hopper_fenicsx.materials.mohr_coulomb import jaumann_update
    transported = convection.apply(history) if convection.active else history
    transported = jaumann_update(transported, grad_v_n.reshape(-1, 2, 2), dt)
    if weight == 1.0:
        return transported
    return history + weight * (transported - history)


class _StressHistory:
    """What both materials share: the committed stress s^n at the quadrature points and the
    step's start state s* computed from it in `begin_step`."""

    def __init__(self, ctx: FormContext, convection, transport_weight: float = 1.0):
        """`convection`: the stress transport of a dynamic scene (None: no transport, and
        no spin gradient compiled); `transport_weight`: 1, or 0 for a quasi-static scene
        that keeps the transport's work without its effect (prune=False)."""
        self.ctx, self.convection = ctx, convection
        self.transport_weight = transport_weight
        self.points = compat.quadrature_points(ctx.mesh, quadrature_degree(ctx.velocity_degree))
        # One value per stress point (the layout of the stress history's points).
        self.scalar_space = compat.quadrature_space(ctx.mesh,
                                                    quadrature_degree(ctx.velocity_degree), 1)
        self._spin_gradient = None if convection is None else dolfinx.fem.Expression(
            ufl.grad(ctx.v_n), self.points)
        self.start = dolfinx.fem.Function(ctx.Q, name="stress_start")

    @staticmethod
    def values(function) -> np.ndarray:
        bs = function.function_space.dofmap.index_map_bs
        return function.x.array.reshape(-1, bs)

    def show_committed(self):
        """Make the trial stress at dt = 0 the committed one (for post-processing)."""
        self.start.x.array[:] = self.ctx.stress_n.x.array

    def load_state(self, other) -> None:
        """Take over another material's committed internal variables (same spaces)."""
        for name, function in self.output_fields().items():
            theirs = other.output_fields().get(name)
            if theirs is not None:
                function.x.array[:] = theirs.x.array

    def begin_step(self):
        history = self.values(self.ctx.stress_n)
        if self.convection is None:
            self.values(self.start)[:] = history
            return
        grad_v = compat.quadrature_values(self._spin_gradient, self.ctx.Q)
        self.values(self.start)[:] = start_of_step(history, grad_v, float(self.ctx.dt.value),
                                                   self.convection, self.transport_weight)


class ElasticMaterial(_StressHistory):
    """Linear isotropic elasticity in rate form: s^{n+1} = s* + D : (dt d(v))."""

    needs_return_map = False

    def __init__(self, spec, ctx: FormContext, convection=None, transport_weight=1.0):
        super().__init__(ctx, convection, transport_weight)
        self.spec = spec
        self.lmbda, self.shear_modulus = lame_parameters(spec.E, spec.nu)
        self._commit_expression = dolfinx.fem.Expression(self.stress(ctx), self.points)

    def stress(self, ctx: FormContext):
        """The step's trial stress as a UFL 4-vector of the unknown velocity."""
        increment = elastic_stress_increment(ctx.dt * ctx.strain_vector(ctx.v),
                                             self.lmbda, self.shear_modulus)
        return self.start + increment

    def stress_jacobian(self, ctx, trial, preconditioner: bool = False):
        return None  # the stress is UFL in v: its derivative comes with the residual's

    def update(self):
        pass

    def update_tangent(self):
        pass

    def commit(self):
        compat.interpolate_quadrature(self.ctx.stress_n, self._commit_expression)

    def output_fields(self) -> dict:
        return {}


class MohrCoulombMaterial(_StressHistory):
    """Non-associated Mohr-Coulomb with a Jaumann rate, returned at the quadrature points.

    The return map is NumPy point maths (`material.py`) evaluated inside the residual
    callback on the trial velocity; the committed history changes only in `commit()`, after
    SNES has converged, so line searches and rejected iterates never touch it. The Jacobian's
    stress block uses the tangent at the iterate where the Jacobian is assembled (the step's
    start in the frozen mode): `consistent` (the return map's derivative) or `elastic`.
    """

    needs_return_map = True
    # At the apex of a cohesionless cone (c = 0: the free surface, the outlet, any point
    # pulled into tension) the return map sends a whole cone of trial states to the zero
    # stress, so its derivative there is exactly zero. A dynamic scene's mass keeps the
    # matrix invertible anyway, and its Jacobian is exact everywhere. A quasi-static scene
    # has no mass: there the assembled matrix adds this fraction of the elastic stiffness
    # at the apex points only (`apex_floor`), and is exact everywhere else, so Newton still
    # converges quadratically once the active set (elastic / plane / edge / apex, stick /
    # slip) has settled and no point stays at the apex. The matrix-free exact action never
    # carries it.
    TANGENT_FLOOR = 1e-3

    def __init__(self, spec, ctx: FormContext, tangent: str = "consistent", convection=None,
                 apex_floor: bool = True, transport_weight: float = 1.0):
        from hopper_fenicsx.materials import mohr_coulomb as point_maths
        super().__init__(ctx, convection, transport_weight)
        self.spec, self.tangent_kind = spec, tangent
        self.floor = self.TANGENT_FLOOR if apex_floor else 0.0
        self.maths = point_maths
        self.point_material = point_maths.MohrCoulomb(
            E=spec.E, nu=spec.nu, phi=spec.phi, psi=spec.psi, c=spec.c,
            tension_cutoff=spec.tension_cutoff_or_none)
        self.D = point_maths.elastic_stiffness(spec.E, spec.nu)
        self.lmbda, self.shear_modulus = lame_parameters(spec.E, spec.nu)
        degree = quadrature_degree(ctx.velocity_degree)
        self.trial = dolfinx.fem.Function(ctx.Q, name="stress")  # of the current iterate
        self.tangent = dolfinx.fem.Function(compat.quadrature_space(ctx.mesh, degree, 16))
        scalar = compat.quadrature_space(ctx.mesh, degree, 1)
        self.apex = dolfinx.fem.Function(scalar, name="apex")  # 1 where the tangent is 0
        self.plastic_strain = dolfinx.fem.Function(scalar, name="equivalent_plastic_strain")
        self.yielded = dolfinx.fem.Function(scalar, name="yielded")
        self._strain = dolfinx.fem.Expression(ctx.dt * ctx.strain_vector(ctx.v), self.points)
        self._result = None

    def stress(self, ctx):
        return self.trial

    def stress_jacobian(self, ctx, trial, preconditioner: bool = False):
        """The stress block: the tangent at the iterate times the trial strain increment.

        The assembled matrix (`preconditioner`) of a quasi-static scene adds the elastic
        floor at the apex points (see TANGENT_FLOOR); the exact Jacobian's action never.
        """
        C = ufl.as_matrix([[self.tangent[4 * i + j] for j in range(4)] for i in range(4)])
        increment = ctx.dt * ctx.strain_vector(trial)
        d_stress = C * increment
        if preconditioner and self.floor > 0:
            d_stress = d_stress + self.floor * self.apex * elastic_stress_increment(
                increment, self.lmbda, self.shear_modulus)
        return ctx.stress_power(d_stress, ctx.w) * ctx.dx

    def _trial_stress(self):
        strain = compat.quadrature_values(self._strain, self.ctx.Q)
        return self.values(self.start) + strain @ self.D.T

    def update(self):
        """The return map on the current iterate: the stress the residual assembles."""
        self._result = self.maths.return_map(self._trial_stress(), self.point_material)
        self.values(self.trial)[:] = self._result.stress

    def update_tangent(self):
        trial = self._trial_stress()
        if self.tangent_kind == "elastic":
            C = np.broadcast_to(self.D, (trial.shape[0], 4, 4))
            self.apex.x.array[:] = 0.0
        else:
            C = self.maths.consistent_tangent(trial, self.point_material)
            region = self.maths.return_map(trial, self.point_material).region
            self.apex.x.array[:] = (region == self.maths.APEX).astype(float)
        self.values(self.tangent)[:] = C.reshape(-1, 16)

    def commit(self):
        self.update()
        self.values(self.ctx.stress_n)[:] = self._result.stress
        self.plastic_strain.x.array[:] += self._result.equivalent_plastic_strain
        # "yielded": the committed stress mobilises the full strength (it lies on the yield
        # surface), whether or not this particular step flowed: the plastic zone of the state.
        stress = self._result.stress
        scale = np.linalg.norm(stress, axis=1) + self.point_material.c + 1.0
        on_surface = self.maths.yield_function(stress, self.point_material) >= -1e-6 * scale
        self.yielded.x.array[:] = (on_surface | self._result.yielded).astype(float)

    def output_fields(self) -> dict:
        return {"equivalent_plastic_strain": self.plastic_strain, "yielded": self.yielded}


def material_for(spec, ctx: FormContext, tangent: str = "consistent", convection=None,
                 apex_floor: bool = True, plan=None, transport_weight: float = 1.0):
    """`apex_floor`: whether the assembled Jacobian needs the apex floor (a scene without
    mass, see MohrCoulombMaterial.TANGENT_FLOOR). An elastic material whose `plan` keeps the
    plasticity (prune=False) runs as Mohr-Coulomb with a cohesion no stress reaches."""
    if spec.model == "elastic" and plan is not None and plan.keeps("plasticity"):
        from hopper_fenicsx.model.pruning import UNREACHABLE_COHESION
        spec = dataclasses.replace(spec, model="mohr_coulomb", c=UNREACHABLE_COHESION)
    if spec.model == "elastic":
        return ElasticMaterial(spec, ctx, convection, transport_weight)
    if spec.model == "mohr_coulomb":
        return MohrCoulombMaterial(spec, ctx, tangent, convection, apex_floor,
                                   transport_weight)
    raise NotImplementedError(f"material model '{spec.model}' is not available")


def viscous_stress(v, mu, radius=None):
    """2 mu dev(d) as a 4-vector [xx, yy, zz, xy]: dev takes a third of the 3-D trace, with
    d_zz = 0 in plane strain and the hoop rate v_r / r in an axisymmetric section."""
    d = strain_vector(v, radius)
    mean = (d[0] + d[1] + d[2]) / 3
    return ufl.as_vector([2 * mu * (d[i] - mean) for i in range(3)] + [2 * mu * d[3]])


def _unless_needed(ctx: FormContext, plan, name: str, form):
    """A term the plan keeps although the scene does not need it (prune=False) is compiled
    and assembled with a zero weight: a Constant, which UFL cannot fold away."""
    return form if plan.needed(name) else ctx.constant(0.0) * form


def bulk_terms(ctx: FormContext, material, scene, plan) -> dict:
    """Cell terms of the residual, by name: the ones `plan` (pruning.plan) keeps."""
    w, rho = ctx.w, scene.material.rho
    quasi_static = scene.loading.quasi_static
    terms = {"stress": ctx.stress_power(material.stress(ctx), w) * ctx.dx}
    if plan.keeps("viscous"):
        mu = scene.material.viscosity if plan.needed("viscous") else 1.0
        terms["viscous"] = _unless_needed(ctx, plan, "viscous", ctx.stress_power(
            viscous_stress(ctx.v, mu, ctx.radius), w) * ctx.dx)
    if plan.keeps("step_viscosity") and quasi_static:
        # A dashpot on the step's departure from its predicted velocity (v^n scaled by the
        # load's rate: v^n while a load ramps, 0 once it holds), viscosity
        # step_viscosity * E * dt. A
        # quasi-static step of rate-independent non-associated Mohr-Coulomb (psi < phi) has
        # lost ellipticity at first yield (Rudnicki and Rice), and on fine meshes its
        # discrete equations had no solution Newton could reach (the fill at mesh_size
        # 0.0175 and 0.0125). mu / (E dt) = 3e-2 makes those steps solvable on 1 and 2
        # ranks; 1e-2 (the ratio the paper's viscosity has at the discharge's dt) still
        # stalled at 0.0175. The term vanishes where the velocity is the predicted one: at
        # rest under a load that holds, in a steady quasi-static flow, and nearly so while
        # a load ramps at a constant rate; it never resists coming to rest.
        predicted = ctx.v_n if ctx.v_predicted is None else ctx.v_predicted
        ratio = scene.solver.step_viscosity if plan.needed("step_viscosity") else 1.0
        dashpot = ratio * ctx.E * ctx.dt * ctx.gradient_product(ctx.v - predicted, w)
        terms["step_viscosity"] = _unless_needed(ctx, plan, "step_viscosity", dashpot * ctx.dx)
    if plan.keeps("step_viscosity") and not quasi_static:
        # The dynamic steps' version: the material's viscosity topped up to
        # dynamic_step_viscosity * E * dt by a dashpot on the step's change of velocity.
        # The gate opening at dt = 0.01 and 0.02 (mu / (E dt) = 2e-3 and 1e-3) took 40-70
        # Newton iterations a step and a line-search failure without it, 8-24 with a total
        # of 1e-2 E dt (the ratio the paper's viscosity has at its own dt). The dashpot
        # acts on v - v^n, O(dt) per step like backward Euler's own error, and vanishes in
        # a steady flow and as dt falls to mu / (1e-2 E).
        top_up = ufl.max_value(
            scene.solver.dynamic_step_viscosity * ctx.E * ctx.dt - scene.material.viscosity, 0.0)
        dashpot = top_up * ctx.gradient_product(ctx.v - ctx.v_n, w)
        terms["step_viscosity"] = _unless_needed(ctx, plan, "step_viscosity", dashpot * ctx.dx)
    if plan.keeps("inertia"):
        terms["inertia"] = _unless_needed(ctx, plan, "inertia", rho * ctx.inverse_dt * ufl.dot(
            ctx.v - ctx.v_n, w) * ctx.dx)
        terms["momentum_convection"] = _unless_needed(ctx, plan, "inertia", rho * ufl.dot(
            ufl.grad(ctx.v) * ctx.v, w) * ctx.dx)
    if plan.keeps("gravity"):
        terms["gravity"] = -rho * ufl.dot(ctx.gravity, w) * ctx.dx
    return terms


def residual(terms: dict):
    """The sum of the named terms (the residual form)."""
    forms = list(terms.values())
    total = forms[0]
    for form in forms[1:]:
        total = total + form
    return total


def lumped_projection(expression, space, dx, name: str = ""):
    """Lumped-mass L2 projection (exact for DG0; a positive smoothing for P1)."""
    test = ufl.TestFunction(space)
    target = dolfinx.fem.Function(space, name=name) if name else dolfinx.fem.Function(space)
    shape = test.ufl_shape
    ones = ufl.as_vector([1.0] * shape[0]) if shape else 1.0
    numerator = dolfinx.fem.form(ufl.inner(expression, test) * dx)
    denominator = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(ufl.inner(ones, test) * dx))
    denominator.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    def update():
        vec = dolfinx.fem.petsc.assemble_vector(numerator)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        vec.pointwiseDivide(vec, denominator)
        dofmap = space.dofmap
        n = dofmap.index_map.size_local * dofmap.index_map_bs
        target.x.array[:n] = vec.array_r[:n]
        target.x.scatter_forward()
        vec.destroy()
        return target

    return target, update

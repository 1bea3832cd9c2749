"""The weak form as a dictionary of named terms, each present only if the scene needs it.

Sign and storage conventions (shared with `materials/`):
- tension positive; a stress state is stored per quadrature point as the 4-vector
  [xx, yy, zz, xy] (plane strain: zz is a real component of the state), or on a 3-D mesh
  as the six-vector [xx, yy, zz, xy, yz, xz] whose first four entries mean the same
  (tensor shear throughout; `stress_components`, docs/three-d.md);
- the unknown is the velocity v; over a step dt the strain increment is dt * sym grad v
  (dt: the scheme's step length dt_eff, and "v^n", "s^n": its base, model.time_scheme);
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

from hopper_fenicsx.materials import interface as materials
from hopper_fenicsx.platform import compat


def quadrature_degree(velocity_degree: int) -> int:
    """The one quadrature degree of the cell integrals and of the stress history.

    The stress of a P_k velocity is a polynomial of degree k - 1 in an elastic cell, so the
    stress-divergence term is integrated exactly with degree 2(k - 1).
    """
    return max(1, 2 * (velocity_degree - 1))


# The 3-D walls' nodal rule on the reference triangle (area 1/2): where the friction is
# returned (facet_quadrature_metadata). P1: the vertices; P2: the mid-side nodes, exact for
# quadratics (a P2 pressure's integral, so the friction sums to mu_w times the normal force).
NODAL_TRIANGLE_RULES = {
    1: ([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], [1.0 / 6.0] * 3),
    2: ([[0.5, 0.5], [0.0, 0.5], [0.5, 0.0]], [1.0 / 6.0] * 3),
}
# A curved 3-D wall's rule (`nodal="lumped"`): every P_k node, weighed by the diagonal of
# the triangle's mass matrix scaled to its area (HRZ lumping; P2: vertices 1/19, mid-sides
# 16/57 of it). A curved wall holds each node's velocity along the node's own normal, which
# needs every node weighed (a P2 vertex left out is free to move through the wall).
LUMPED_TRIANGLE_RULES = {
    1: NODAL_TRIANGLE_RULES[1],
    2: ([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [0.0, 0.5], [0.5, 0.0]],
        [0.5 / 19.0] * 3 + [0.5 * 16.0 / 57.0] * 3),
}


def facet_quadrature_metadata(velocity_degree: int, gdim: int = 2,
                              nodal: bool | str = False) -> dict:
    """Boundary integrals use the Gauss-Lobatto rule whose points are the P_k nodes of the
    facet (Simpson for P2, trapezoid for P1).

    The wall's friction return then happens exactly at the nodes where its history is stored
    and its stations are reported, so a converged state committed as history is still in
    equilibrium (a Gauss rule would re-project the history and leave a residual at corners).
    The rule is exact to degree 2k - 1, enough for a P_k traction times a constant.

    A 3-D mesh's triangles have no rule on all the P2 nodes that integrates a uniform
    traction right with positive weights (the vertices' consistent share is zero), so there
    the normal penalty uses the Gauss rule of degree 2k, and the friction (`nodal`) the rule
    on the nodes that carry a P_k traction's resultant, NODAL_TRIANGLE_RULES: its return is
    then the nodal history's, as in 2-D (docs/three-d.md). A curved wall (`nodal="lumped"`)
    integrates both on LUMPED_TRIANGLE_RULES.
    """
    if gdim == 3 and nodal:
        rules = LUMPED_TRIANGLE_RULES if nodal == "lumped" else NODAL_TRIANGLE_RULES
        points, weights = rules[velocity_degree]
        # Tuples, not arrays: UFL hashes the metadata through str().
        return {"quadrature_rule": "custom", "quadrature_degree": 2,
                "quadrature_points": tuple(map(tuple, points)),
                "quadrature_weights": tuple(weights)}
    if gdim == 3:
        return {"quadrature_degree": 2 * velocity_degree}
    return {"quadrature_rule": "GLL", "quadrature_degree": 2 * velocity_degree - 1}


def stress_components(gdim: int) -> int:
    """Values per stress point on a mesh of geometric dimension `gdim`: 4 in a plane or
    axisymmetric section, 6 in 3-D."""
    if gdim not in (2, 3):
        raise ValueError(f"a stress state has no layout in {gdim} dimensions")
    return 4 if gdim == 2 else 6


# The (i, j) of the shear entries of a 3-D state after its normal ones: xy, yz, xz.
SHEAR_3D = ((0, 1), (1, 2), (0, 2))


def as_tensor2(s):
    """The in-plane 2x2 tensor of a stress 4-vector [xx, yy, zz, xy]."""
    return ufl.as_tensor([[s[0], s[3]], [s[3], s[1]]])


def as_tensor(s):
    """The tensor a state acts on grad w with: the in-plane 2x2 one of a 4-vector (zz is the
    out-of-plane or hoop component), the 3x3 one of a six-vector."""
    if s.ufl_shape[0] == 4:
        return as_tensor2(s)
    return ufl.as_tensor([[s[0], s[3], s[5]], [s[3], s[1], s[4]], [s[5], s[4], s[2]]])


def strain_vector(v, radius=None):
    """sym grad v as the state vector of its dimension (tensor shear). In 2-D the 4-vector
    [xx, yy, zz, xy]: zz = 0 in plane strain, the hoop strain v_r / r given the `radius` of
    an axisymmetric section; in 3-D [xx, yy, zz, xy, yz, xz]."""
    e = ufl.sym(ufl.grad(v))
    if v.ufl_shape[0] == 3:
        if radius is not None:
            raise ValueError("an axisymmetric section is two-dimensional")
        return ufl.as_vector([e[i, i] for i in range(3)] + [e[i, j] for i, j in SHEAR_3D])
    return ufl.as_vector([e[0, 0], e[1, 1], 0.0 if radius is None else v[0] / radius, e[0, 1]])


def stress_power(s, w, radius=None):
    """The virtual power density s : d(w) of a state vector: the tensor part, plus the hoop
    stress times the hoop strain w_r / r in an axisymmetric section."""
    power = ufl.inner(as_tensor(s), ufl.grad(w))
    return power if radius is None else power + s[2] * w[0] / radius


def gradient_product(a, w, radius=None):
    """grad a : grad w of the dashpots and the continuation viscosity (any dimension), with
    the hoop part a_r w_r / r^2 of the vector gradient in an axisymmetric section (so that
    it resists a radial motion as it does any other)."""
    product = ufl.inner(ufl.grad(a), ufl.grad(w))
    return product if radius is None else product + a[0] * w[0] / radius ** 2


@dataclass
class FormContext:
    """What a term needs to write itself: the mesh, the fields, the measures, the constants."""
    mesh: object
    facet_tags: object
    boundary_ids: dict  # physical name -> facet tag
    velocity_degree: int
    V: object  # velocity space
    Q: object  # stress-history quadrature space (stress_components values a point)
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
    # What a step starts from (model.time_scheme): v^n and s^n in backward Euler (these
    # same Functions), BDF2's combination of the last two levels otherwise.
    v_base: object = None
    stress_base: object = None
    # The width of the friction return's smoothed corner (walls.FrictionWall), a share of
    # the limit: 0 but in the solver's continuation stages (a Constant; None: always 0).
    friction_smoothing: object = None
    # A copy of v made where the multigrid's preconditioning matrix is assembled
    # (Problem.before_jacobian): the friction limit of that matrix's form is read at it, so
    # that it has no derivative (walls.FrictionWall.preconditioner_terms). None: no such form.
    v_frozen: object = None
    # How the stress sees the volumetric strain (solver.volumetric, resolved): "full" at
    # every point, or "cell_mean", each cell's mean (B-bar, model.volumetric).
    volumetric: str = "full"

    def __post_init__(self):
        self.v_base = self.v_n if self.v_base is None else self.v_base
        self.stress_base = self.stress_n if self.stress_base is None else self.stress_base
        if self.Q.dofmap.index_map_bs != self.stress_components:
            raise ValueError(f"Q holds {self.Q.dofmap.index_map_bs} values a point; a state "
                             f"on this {self.mesh.geometry.dim}-D mesh has "
                             f"{self.stress_components}")

    @property
    def two_levels(self) -> bool:
        """Whether the scheme keeps x^(n-1) besides x^n (BDF2: model.time_scheme)."""
        return self.v_base is not self.v_n

    @property
    def stress_components(self) -> int:
        """Values of a stress state: 4 on a 2-D mesh, 6 on a 3-D one."""
        return stress_components(self.mesh.geometry.dim)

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

    def ds(self, name: str, weighted: bool = True, nodal: bool | str = False):
        """The named boundary's measure; `weighted=False`: without r, for its geometry
        (length, normal), which an axis at r = 0 has too; `nodal`: the friction's rule
        (the same one in 2-D, facet_quadrature_metadata)."""
        measure = ufl.Measure("ds", domain=self.mesh, subdomain_data=self.facet_tags,
                              metadata=facet_quadrature_metadata(
                                  self.velocity_degree, self.mesh.geometry.dim, nodal))
        measure = measure(self.boundary_ids[name])
        return self._weighted(measure) if weighted else measure

    def _weighted(self, measure):
        return measure if self.radius is None else RadialMeasure(measure, self.radius)

    @property
    def normal(self):
        return ufl.FacetNormal(self.mesh)

    def constant(self, value):
        return dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(value))

    # What a material uses to keep its history (materials.interface.FormContext).
    @property
    def quadrature_degree(self) -> int:
        return quadrature_degree(self.velocity_degree)

    @property
    def points(self):
        """The reference points of the stress history's quadrature rule."""
        return compat.quadrature_points(self.mesh, self.quadrature_degree)

    @property
    def point_cells(self):
        """(cells incl. ghosts, points a cell): each cell's history point indices."""
        return compat.cell_dofs(self.Q)

    @property
    def point_weights(self):
        """The history rule's weights scaled to sum to 1 (an affine cell's mean)."""
        weights = compat.quadrature_weights(self.mesh, self.quadrature_degree)
        return weights / weights.sum()

    def point_space(self, size: int):
        """A quadrature space of `size` values per history point."""
        return compat.quadrature_space(self.mesh, self.quadrature_degree, size)

    def function(self, space, name: str | None = None):
        return dolfinx.fem.Function(space) if name is None else dolfinx.fem.Function(
            space, name=name)

    def point_expression(self, expression):
        return dolfinx.fem.Expression(expression, self.points)

    def point_values(self, expression, space=None):
        return compat.quadrature_values(expression, self.Q if space is None else space)

    def interpolate_points(self, function, expression) -> None:
        compat.interpolate_quadrature(function, expression)


class RadialMeasure:
    """A UFL measure whose integrals carry the weight r: `f * RadialMeasure(dx, r)` is
    `f * r * dx`. The terms are written once, `integrand * ctx.dx`, for the plane and the
    axisymmetric scene alike; the weight lives here only."""

    def __init__(self, measure, radius):
        self.measure, self.radius = measure, radius

    def __rmul__(self, integrand):
        return (integrand * self.radius) * self.measure


def material_for(spec, ctx: FormContext, tangent: str = "consistent", convection=None,
                 apex_floor: bool = True, plan=None, transport_weight: float = 1.0):
    """The scene's material (materials.interface.MATERIALS). `apex_floor`: whether the
    assembled Jacobian needs the apex floor (a scene without mass, see
    MohrCoulombMaterial.TANGENT_FLOOR). An elastic material whose `plan` keeps the
    plasticity (prune=False) runs as Mohr-Coulomb with a cohesion no stress reaches."""
    if spec.model == "elastic" and plan is not None and plan.keeps("plasticity"):
        from hopper_fenicsx.model.pruning import UNREACHABLE_COHESION
        spec = dataclasses.replace(spec, model="mohr_coulomb", c=UNREACHABLE_COHESION)
    cls = materials.material_class(spec.model)
    options = {"tangent": tangent, "apex_floor": apex_floor} if cls.needs_return_map else {}
    return cls(spec, ctx, convection=convection, transport_weight=transport_weight, **options)


def rate_law_for(scene, plan):
    """The scene's rate law as the terms use it: at its own coefficients where the scene
    needs it, at coefficient 1 where the plan keeps it at zero weight (prune=False)."""
    return materials.rate_law_for(scene.material, unit=not plan.needed("viscous"))


def total_stress(history, law, ctx, v):
    """The stress the walls and supports carry: the rate-independent history plus the rate
    law's stress of v (None: no rate law), as the residual's "stress" and "viscous" terms
    sum it. The XDMF writes this of the committed state."""
    return history if law is None else history + law.stress(ctx, v)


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
        law = rate_law_for(scene, plan)
        terms["viscous"] = _unless_needed(ctx, plan, "viscous", ctx.stress_power(
            law.stress(ctx, ctx.v), w) * ctx.dx)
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
        floor = materials.rate_law_for(scene.material).floor_viscosity
        top_up = ufl.max_value(scene.solver.dynamic_step_viscosity * ctx.E * ctx.dt - floor, 0.0)
        dashpot = top_up * ctx.gradient_product(ctx.v - ctx.v_base, w)
        terms["step_viscosity"] = _unless_needed(ctx, plan, "step_viscosity", dashpot * ctx.dx)
    if plan.keeps("inertia"):
        terms["inertia"] = _unless_needed(ctx, plan, "inertia", rho * ctx.inverse_dt * ufl.dot(
            ctx.v - ctx.v_base, w) * ctx.dx)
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

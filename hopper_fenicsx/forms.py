"""The weak form as a dictionary of named terms, each present only if the scene needs it.

Sign and storage conventions (shared with `material.py`):
- tension positive; a stress state is stored per quadrature point as the 4-vector
  [xx, yy, zz, xy] (plane strain: zz is a real component of the state);
- the unknown is the velocity v; over a step dt the strain increment is dt * sym grad v.

The residual of a step is `F(v; w) = sum(terms.values())`; its Jacobian is derived from the
same sum, so a term that is absent from the dictionary is absent from both.
"""
from __future__ import annotations

from dataclasses import dataclass

import dolfinx.fem
import numpy as np
import ufl
from petsc4py import PETSc

from . import compat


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


def strain_vector(v):
    """sym grad v as the 4-vector [xx, yy, zz = 0, xy] (tensor shear)."""
    e = ufl.sym(ufl.grad(v))
    return ufl.as_vector([e[0, 0], e[1, 1], 0.0, e[0, 1]])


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
    u: object  # accumulated displacement (the integral of v), for the wall penalty
    stress_n: object  # committed stress history
    dt: object  # Constant
    time: object  # Constant: the end time of the current step
    gravity: object  # Constant vector (m/s2)
    E: float

    @property
    def w(self):
        return ufl.TestFunction(self.V)

    @property
    def dx(self):
        degree = quadrature_degree(self.velocity_degree)
        return ufl.Measure("dx", domain=self.mesh,
                           metadata={"quadrature_degree": degree, "quadrature_scheme": "default"})

    def ds(self, name: str):
        measure = ufl.Measure("ds", domain=self.mesh, subdomain_data=self.facet_tags,
                              metadata=facet_quadrature_metadata(self.velocity_degree))
        return measure(self.boundary_ids[name])

    @property
    def normal(self):
        return ufl.FacetNormal(self.mesh)

    def constant(self, value):
        return dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(value))


class ElasticMaterial:
    """Linear isotropic elasticity in rate form: s^{n+1} = s^n + D : (dt d(v))."""

    needs_return_map = False

    def __init__(self, spec):
        self.spec = spec
        self.lmbda, self.shear_modulus = lame_parameters(spec.E, spec.nu)

    def stress(self, ctx: FormContext):
        """The step's trial stress as a UFL 4-vector of the unknown velocity."""
        increment = elastic_stress_increment(ctx.dt * strain_vector(ctx.v),
                                             self.lmbda, self.shear_modulus)
        return ctx.stress_n + increment


def material_for(spec):
    if spec.model == "elastic":
        return ElasticMaterial(spec)
    raise NotImplementedError(f"material model '{spec.model}' is not available yet")


def bulk_terms(ctx: FormContext, material, scene) -> dict:
    """Cell terms of the residual, by name."""
    terms = {"stress": ufl.inner(as_tensor2(material.stress(ctx)), ufl.grad(ctx.w)) * ctx.dx}
    if scene.loading.gravity > 0:
        terms["gravity"] = -scene.material.rho * ufl.dot(ctx.gravity, ctx.w) * ctx.dx
    return terms


def residual(terms: dict):
    """The sum of the named terms (the residual form)."""
    forms = list(terms.values())
    total = forms[0]
    for form in forms[1:]:
        total = total + form
    return total


class StressUpdate:
    """Commits the converged trial stress into the quadrature history."""

    def __init__(self, ctx: FormContext, material):
        points = compat.quadrature_points(ctx.mesh, quadrature_degree(ctx.velocity_degree))
        self._expression = dolfinx.fem.Expression(material.stress(ctx), points)
        self._target = ctx.stress_n

    def commit(self):
        compat.interpolate_quadrature(self._target, self._expression)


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

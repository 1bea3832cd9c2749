"""Convergence of the cell operator on a manufactured solution: one step from a stress-free
state, v prescribed on the boundary. `elastic`: the quasi-static stress term alone;
`dynamic`: stress, viscous, inertia and momentum convection together (the discharge's
terms), solved by Newton since the convection makes it nonlinear. Both in plane strain and
on an axisymmetric section whose left edge is the axis (x = r in [0, 1]), the source from
the divergence in cylindrical coordinates, written here apart from the weak form."""
import types

import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.mesh
import dolfinx.nls.petsc
import numpy as np
import pytest
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from hopper_fenicsx.platform import compat
from hopper_fenicsx.model import forms
from hopper_fenicsx.model import pruning
from hopper_fenicsx.materials.elastic import ElasticMaterial, hooke_increment
from hopper_fenicsx.materials.newtonian import Newtonian
from hopper_fenicsx.scene.spec import MaterialSpec

pytestmark = pytest.mark.parallel

RHO, VISCOSITY = 1600.0, 1000.0


def exact_velocity(x, axisymmetric: bool = False):
    if axisymmetric:  # smooth about the axis: v_r odd in r, v_z even
        return ufl.as_vector([ufl.sin(np.pi * x[0]) * ufl.cos(0.5 * np.pi * x[1]),
                              ufl.cos(0.5 * np.pi * x[0]) * (1 + 0.3 * x[1] ** 2)])
    return ufl.as_vector([ufl.sin(np.pi * x[0]) * ufl.cos(0.5 * np.pi * x[1]),
                          0.3 * x[0] * x[1] ** 2 + ufl.exp(0.5 * x[0])])


def divergence(s, x, axisymmetric: bool):
    """div of a stress 4-vector [xx, yy, zz, xy]; in cylindrical coordinates (x = r, y = z,
    zz the hoop stress) with the terms (s_rr - s_tt) / r and s_rz / r."""
    d = ufl.div(forms.as_tensor2(s))
    if not axisymmetric:
        return d
    return d + ufl.as_vector([(s[0] - s[2]) / x[0], s[3] / x[0]])


def scene_with(terms: str):
    dynamic = terms == "dynamic"
    return types.SimpleNamespace(
        material=MaterialSpec(model="elastic", rho=RHO, viscosity=VISCOSITY if dynamic else 0.0),
        loading=types.SimpleNamespace(gravity=0.0, quasi_static=not dynamic), boundaries={})


def l2_error(n: int, degree: int, terms: str, axisymmetric: bool = False) -> float:
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, n, n)
    V = compat.vector_space(mesh, degree)
    Q = compat.quadrature_space(mesh, forms.quadrature_degree(degree), 4)
    v, v_n, stress_n = dolfinx.fem.Function(V), dolfinx.fem.Function(V), dolfinx.fem.Function(Q)
    material = MaterialSpec(E=5e7, nu=0.3)
    dt = dolfinx.fem.Constant(mesh, PETSc.ScalarType(0.01))
    ctx = forms.FormContext(mesh=mesh, facet_tags=None, boundary_ids={},
                            velocity_degree=degree, V=V, Q=Q, v=v, v_n=v_n,
                            stress_n=stress_n, dt=dt, inverse_dt=dolfinx.fem.Constant(
                                mesh, PETSc.ScalarType(100.0)),
                            time=dt, gravity=None, E=material.E, axisymmetric=axisymmetric)
    elastic = ElasticMaterial(material, ctx)
    scene = scene_with(terms)
    x = ufl.SpatialCoordinate(mesh)
    v_exact = exact_velocity(x, axisymmetric)
    stress_exact = hooke_increment(
        dt * forms.strain_vector(v_exact, ctx.radius), elastic.lmbda, elastic.shear_modulus)
    source = -divergence(stress_exact, x, axisymmetric)
    if terms == "dynamic":
        source += (-divergence(Newtonian(MaterialSpec(viscosity=VISCOSITY)).stress(ctx, v_exact),
                               x, axisymmetric)
                   + RHO * v_exact / dt + RHO * ufl.grad(v_exact) * v_exact)
    weight = x[0] if axisymmetric else 1.0
    named = forms.bulk_terms(ctx, elastic, scene, pruning.plan(scene))
    assert set(named) == ({"stress"} if terms == "elastic" else
                          {"stress", "viscous", "inertia", "momentum_convection"})
    F = forms.residual(named) - weight * ufl.dot(source, ctx.w) * ufl.dx(degree=2 * degree + 2)
    boundary = dolfinx.mesh.locate_entities_boundary(mesh, 1, lambda X: np.full(X.shape[1], True))
    g = dolfinx.fem.Function(V)
    g.interpolate(dolfinx.fem.Expression(v_exact, compat.interpolation_points(V)))
    bc = dolfinx.fem.dirichletbc(g, dolfinx.fem.locate_dofs_topological(V, 1, boundary))
    problem = dolfinx.fem.petsc.NonlinearProblem(F, v, bcs=[bc])
    newton = dolfinx.nls.petsc.NewtonSolver(mesh.comm, problem)
    newton.convergence_criterion = "incremental"
    newton.rtol, newton.atol, newton.max_it = 1e-11, 1e-13, 10
    ksp = newton.krylov_solver
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    iterations, converged = newton.solve(v)
    assert converged
    assert iterations <= (2 if terms == "elastic" else 8)  # linear: the 2nd checks
    error = dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        weight * ufl.inner(v - v_exact, v - v_exact) * ufl.dx(degree=2 * degree + 2)))
    return np.sqrt(mesh.comm.allreduce(error, op=MPI.SUM))


@pytest.mark.parametrize("geometry", ["plane", "axisymmetric"])
@pytest.mark.parametrize("terms", ["elastic", "dynamic"])
@pytest.mark.parametrize("degree, minimum_rate", [(1, 1.8), (2, 2.8)])
def test_manufactured_solution_rate(degree, minimum_rate, terms, geometry):
    sizes = [8, 16, 32]
    errors = [l2_error(n, degree, terms, geometry == "axisymmetric") for n in sizes]
    rates = -np.polyfit(np.log(sizes), np.log(errors), 1)[0]
    assert rates >= minimum_rate, (f"P{degree} {terms} {geometry}: errors {errors}, "
                                   f"rate {rates:.2f}")

"""Convergence of the quasi-static elastic operator (the `stress` term) on a manufactured
solution: one step from a stress-free state, v prescribed on the boundary."""
import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.mesh
import numpy as np
import pytest
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from hopper_fenicsx import compat, forms
from hopper_fenicsx.scene import MaterialSpec

pytestmark = pytest.mark.parallel


def exact_velocity(x):
    return ufl.as_vector([ufl.sin(np.pi * x[0]) * ufl.cos(0.5 * np.pi * x[1]),
                          0.3 * x[0] * x[1] ** 2 + ufl.exp(0.5 * x[0])])


def l2_error(n: int, degree: int) -> float:
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, n, n)
    V = compat.vector_space(mesh, degree)
    Q = compat.quadrature_space(mesh, forms.quadrature_degree(degree), 4)
    v, stress_n = dolfinx.fem.Function(V), dolfinx.fem.Function(Q)
    material = MaterialSpec(E=5e7, nu=0.3)
    dt = dolfinx.fem.Constant(mesh, PETSc.ScalarType(0.01))
    ctx = forms.FormContext(mesh=mesh, facet_tags=None, boundary_ids={},
                            velocity_degree=degree, V=V, Q=Q, v=v, v_n=v, u=v,
                            stress_n=stress_n, dt=dt, time=dt, gravity=None, E=material.E)
    elastic = forms.ElasticMaterial(material, ctx)
    x = ufl.SpatialCoordinate(mesh)
    v_exact = exact_velocity(x)
    stress_exact = forms.as_tensor2(forms.elastic_stress_increment(
        dt * forms.strain_vector(v_exact), elastic.lmbda, elastic.shear_modulus))
    body_force = -ufl.div(stress_exact)
    # The residual's stress term is the operator under test; linear in v, so one solve.
    F = forms.bulk_terms(ctx, elastic, _NoGravityScene())["stress"] \
        - ufl.dot(body_force, ctx.w) * ufl.dx(degree=2 * degree + 2)
    a = ufl.derivative(F, v, ufl.TrialFunction(V))
    L = -ufl.replace(F, {v: ufl.as_vector([0.0, 0.0])})
    boundary = dolfinx.mesh.locate_entities_boundary(mesh, 1, lambda X: np.full(X.shape[1], True))
    g = dolfinx.fem.Function(V)
    g.interpolate(dolfinx.fem.Expression(v_exact, compat.interpolation_points(V)))
    bc = dolfinx.fem.dirichletbc(g, dolfinx.fem.locate_dofs_topological(V, 1, boundary))
    problem = dolfinx.fem.petsc.LinearProblem(
        a, L, bcs=[bc], u=v, petsc_options={"ksp_type": "preonly", "pc_type": "lu",
                                            "pc_factor_mat_solver_type": "mumps"})
    problem.solve()
    error = dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        ufl.inner(v - v_exact, v - v_exact) * ufl.dx(degree=2 * degree + 2)))
    return np.sqrt(mesh.comm.allreduce(error, op=MPI.SUM))


class _NoGravityScene:
    class loading:
        gravity = 0.0


@pytest.mark.parametrize("degree, minimum_rate", [(1, 1.8), (2, 2.8)])
def test_manufactured_solution_rate(degree, minimum_rate):
    sizes = [8, 16, 32]
    errors = [l2_error(n, degree) for n in sizes]
    rates = -np.polyfit(np.log(sizes), np.log(errors), 1)[0]
    assert rates >= minimum_rate, f"P{degree}: errors {errors}, rate {rates:.2f}"

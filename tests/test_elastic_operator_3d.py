"""The cell operator in three dimensions: a manufactured solution on the unit cube (one step
from a stress-free state, v prescribed on the boundary; `elastic`: the stress term alone,
`dynamic`: stress, viscous, inertia and momentum convection, as tests/test_elastic_operator.py
in the plane), the rigid-body modes the multigrid takes as near-nullspace, and GAMG's
iteration counts on a clamped cube under refinement. The source is the divergence of the
exact stress written here, apart from the weak form's stress_power."""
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

from hopper_fenicsx.materials.elastic import ElasticMaterial, hooke_increment
from hopper_fenicsx.model import forms
from hopper_fenicsx.model import pruning
from hopper_fenicsx.numerics import linear
from hopper_fenicsx.platform import compat
from hopper_fenicsx.scene.spec import MaterialSpec

pytestmark = pytest.mark.parallel

RHO, VISCOSITY, DT = 1600.0, 1000.0, 0.01


def exact_velocity(x):
    """Smooth, every component varying in every coordinate, no symmetry the mesh shares."""
    return ufl.as_vector([
        ufl.sin(np.pi * x[0]) * ufl.cos(0.5 * np.pi * x[1]) * (1 + 0.5 * x[2]),
        0.3 * x[0] * x[1] ** 2 + ufl.exp(0.5 * x[0]) * ufl.cos(0.5 * np.pi * x[2]),
        ufl.cos(0.5 * np.pi * x[0]) * ufl.sin(np.pi * x[1]) * (1 + 0.3 * x[2] ** 2)])


def divergence(s):
    """div of a six-vector [xx, yy, zz, xy, yz, xz], row by row, from its entries."""
    tensor = [[s[0], s[3], s[5]], [s[3], s[1], s[4]], [s[5], s[4], s[2]]]
    return ufl.as_vector([sum(tensor[i][j].dx(j) for j in range(3)) for i in range(3)])


def context(n: int, degree: int):
    """A FormContext on the n^3 unit cube (6 n^3 tetrahedra), from a stress-free state."""
    mesh = dolfinx.mesh.create_unit_cube(MPI.COMM_WORLD, n, n, n)
    V = compat.vector_space(mesh, degree)
    Q = compat.quadrature_space(mesh, forms.quadrature_degree(degree),
                                forms.stress_components(mesh.geometry.dim))
    dt = dolfinx.fem.Constant(mesh, PETSc.ScalarType(DT))
    return forms.FormContext(
        mesh=mesh, facet_tags=None, boundary_ids={}, velocity_degree=degree, V=V, Q=Q,
        v=dolfinx.fem.Function(V), v_n=dolfinx.fem.Function(V),
        stress_n=dolfinx.fem.Function(Q), dt=dt,
        inverse_dt=dolfinx.fem.Constant(mesh, PETSc.ScalarType(1 / DT)), time=dt,
        gravity=None, E=MaterialSpec().E)


def scene_with(terms: str):
    dynamic = terms == "dynamic"
    return types.SimpleNamespace(
        material=MaterialSpec(model="elastic", rho=RHO, viscosity=VISCOSITY if dynamic else 0.0),
        loading=types.SimpleNamespace(gravity=0.0, quasi_static=not dynamic), boundaries={})


def whole_boundary_bc(ctx, values):
    mesh = ctx.mesh
    facets = dolfinx.mesh.locate_entities_boundary(
        mesh, 2, lambda X: np.full(X.shape[1], True))
    g = dolfinx.fem.Function(ctx.V)
    g.interpolate(dolfinx.fem.Expression(values, compat.interpolation_points(ctx.V)))
    return dolfinx.fem.dirichletbc(g, dolfinx.fem.locate_dofs_topological(ctx.V, 2, facets))


def l2_error(n: int, degree: int, terms: str) -> float:
    ctx = context(n, degree)
    scene = scene_with(terms)
    elastic = ElasticMaterial(scene.material, ctx)
    x = ufl.SpatialCoordinate(ctx.mesh)
    v_exact = exact_velocity(x)
    e = ufl.sym(ufl.grad(v_exact))  # the exact strain rate, written apart from strain_vector
    rate = ufl.as_vector([e[0, 0], e[1, 1], e[2, 2], e[0, 1], e[1, 2], e[0, 2]])
    source = -divergence(hooke_increment(DT * rate, elastic.lmbda, elastic.shear_modulus))
    if terms == "dynamic":
        mean = (rate[0] + rate[1] + rate[2]) / 3
        viscous = ufl.as_vector([2 * VISCOSITY * (rate[i] - (mean if i < 3 else 0.0))
                                 for i in range(6)])
        source += -divergence(viscous) + RHO * v_exact / DT + RHO * ufl.grad(v_exact) * v_exact
    named = forms.bulk_terms(ctx, elastic, scene, pruning.plan(scene))
    assert set(named) == ({"stress"} if terms == "elastic" else
                          {"stress", "viscous", "inertia", "momentum_convection"})
    dx_exact = ufl.dx(degree=2 * degree + 2)
    F = forms.residual(named) - ufl.dot(source, ctx.w) * dx_exact
    problem = dolfinx.fem.petsc.NonlinearProblem(F, ctx.v, bcs=[whole_boundary_bc(ctx, v_exact)])
    newton = dolfinx.nls.petsc.NewtonSolver(ctx.mesh.comm, problem)
    newton.convergence_criterion = "incremental"
    newton.rtol, newton.atol, newton.max_it = 1e-11, 1e-13, 10
    ksp = newton.krylov_solver
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    iterations, converged = newton.solve(ctx.v)
    assert converged
    assert iterations <= (2 if terms == "elastic" else 8)  # linear: the 2nd checks
    v = ctx.v
    assert np.all(np.isfinite(v.x.array))  # MUMPS without METIS can return NaN silently
    error = dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        ufl.inner(v - v_exact, v - v_exact) * dx_exact))
    return np.sqrt(ctx.mesh.comm.allreduce(error, op=MPI.SUM))


@pytest.mark.parametrize("terms", ["elastic", "dynamic"])
@pytest.mark.parametrize("degree, sizes, minimum_rate", [(1, [3, 6, 12], 1.8),
                                                         (2, [2, 4, 8], 2.8)])
def test_manufactured_solution_rate_3d(degree, sizes, minimum_rate, terms):
    errors = [l2_error(n, degree, terms) for n in sizes]
    rate = -np.polyfit(np.log(sizes), np.log(errors), 1)[0]
    last = np.log(errors[-2] / errors[-1]) / np.log(sizes[-1] / sizes[-2])
    # the fit and the finest pair both: a rate that is asymptotic, not a lucky average
    assert min(rate, last) >= minimum_rate, (f"P{degree} {terms}: errors {errors}, "
                                             f"rate {rate:.2f}, last pair {last:.2f}")


def stress_operator(ctx, bcs=()):
    """The assembled Jacobian of the project's "stress" term (elastic, dt E scaled)."""
    scene = scene_with("elastic")
    elastic = ElasticMaterial(scene.material, ctx)
    stress = forms.bulk_terms(ctx, elastic, scene, pruning.plan(scene))["stress"]
    a = dolfinx.fem.form(ufl.derivative(stress, ctx.v, ufl.TrialFunction(ctx.V)))
    A = dolfinx.fem.petsc.assemble_matrix(a, bcs=list(bcs))
    A.assemble()
    return A


@pytest.mark.parametrize("degree", [1, 2])
def test_rigid_body_modes_3d(degree):
    """Six orthonormal modes, each in the kernel of the unconstrained elastic operator."""
    ctx = context(3, degree)
    A = stress_operator(ctx)
    modes = linear.rigid_body_modes(ctx.V).getVecs()
    assert len(modes) == 6
    gram = np.array([[a.dot(b) for b in modes] for a in modes])
    assert np.allclose(gram, np.eye(6), atol=1e-12), gram
    scale = A.norm(PETSc.NormType.NORM_INFINITY)
    image = A.createVecLeft()
    for k, mode in enumerate(modes):
        A.mult(mode, image)
        assert image.norm() <= 1e-10 * scale, f"mode {k}: |A m| / |A| = {image.norm() / scale}"
    # and the operator is not small on a motion that strains the body
    ctx.v.interpolate(lambda X: np.stack([X[1] * X[2], X[0] ** 2, X[1]]))
    strained = compat.petsc_vec(ctx.v).copy()
    strained.normalize()
    A.mult(strained, image)
    assert image.norm() >= 1e-3 * scale


def gamg_iterations(n: int, degree: int, modes: bool = True) -> int:
    """CG + GAMG (the rigid-body modes as near-nullspace) on the cube clamped at x = 0
    under its own weight: the iterations to a relative residual of 1e-8."""
    ctx = context(n, degree)
    facets = dolfinx.mesh.locate_entities_boundary(ctx.mesh, 2, lambda X: np.isclose(X[0], 0))
    clamp = dolfinx.fem.dirichletbc(np.zeros(3, dtype=PETSc.ScalarType),
                                    dolfinx.fem.locate_dofs_topological(ctx.V, 2, facets), ctx.V)
    A = stress_operator(ctx, [clamp])
    if modes:
        A.setNearNullSpace(linear.rigid_body_modes(ctx.V))
    weight = dolfinx.fem.Constant(ctx.mesh, np.array([0.0, 0.0, -RHO * 9.81]))
    L = dolfinx.fem.form(ufl.dot(weight, ctx.w) * ufl.dx)
    b = dolfinx.fem.petsc.assemble_vector(L)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    compat.set_bc(b, [clamp])
    ksp = PETSc.KSP().create(ctx.mesh.comm)
    ksp.setOptionsPrefix(f"gamg3d_{n}_{degree}_")
    ksp.setOperators(A)
    ksp.setType("cg")
    ksp.setTolerances(rtol=1e-8, max_it=500)
    ksp.getPC().setType("gamg")
    ksp.setFromOptions()
    x = A.createVecRight()
    ksp.solve(b, x)
    assert ksp.getConvergedReason() > 0, ksp.getConvergedReason()
    assert np.isfinite(x.norm())
    return ksp.getIterationNumber()


@pytest.mark.parametrize("degree, sizes", [(1, [8, 16, 32]), (2, [3, 6, 12])])
def test_gamg_iterations_bounded_3d(degree, sizes):
    """With the six modes GAMG's iteration count stays bounded as h halves twice, and the
    rotations are what keeps it so: with the translations alone (GAMG's default for a
    block size of 3) the finest mesh takes many more.

    The counts move by a few from run to run under MPI (GAMG's parallel aggregation) and
    between PETSc 3.18 and 3.22: measured growth over the two halvings 1.2-1.62x, and
    translations alone 1.55-2.1x the count with the modes, so the bounds are 1.8x and 1.4x."""
    counts = [gamg_iterations(n, degree) for n in sizes]
    assert max(counts) <= 1.8 * counts[0], counts
    assert gamg_iterations(sizes[-1], degree, modes=False) >= 1.4 * counts[-1], counts


def test_point_twins_embed_the_plane():
    """The 3-D Jaumann rotation and viscous stress on point arrays reduce to the plane ones
    for an in-plane gradient and state (yz = xz = 0), and a rigid spin about any axis leaves
    the trace and the norm of a state unchanged to first order."""
    from hopper_fenicsx.materials.kinematics import jaumann_update, jaumann_update_3d
    from hopper_fenicsx.materials.newtonian import viscous_stress
    rng = np.random.default_rng(3)
    plane = rng.normal(size=(20, 4))
    L2 = rng.normal(size=(20, 2, 2))
    L3 = np.zeros((20, 3, 3))
    L3[:, :2, :2] = L2
    state = np.concatenate([plane, np.zeros((20, 2))], axis=1)
    rotated = jaumann_update_3d(state, L3, 0.01)
    assert np.allclose(rotated[:, :4], jaumann_update(plane, L2, 0.01), rtol=0, atol=1e-14)
    assert np.allclose(rotated[:, 4:], 0.0, atol=1e-15)
    assert np.allclose(viscous_stress(L3, 2.0)[:, :4], viscous_stress(L2, 2.0), atol=1e-13)
    spin = rng.normal(size=(20, 3, 3))
    spin -= spin.transpose(0, 2, 1)
    general = rng.normal(size=(20, 6))
    dt = 1e-6
    after = jaumann_update_3d(general, spin, dt)
    norm = lambda s: np.sum(s[:, :3] ** 2, axis=1) + 2 * np.sum(s[:, 3:] ** 2, axis=1)
    assert np.allclose(after[:, :3].sum(axis=1), general[:, :3].sum(axis=1), atol=1e-13)
    assert np.allclose(norm(after), norm(general), rtol=1e-9)

"""The Jacobian the solver applies is the residual's derivative.

On a flowing state (a coarse discharge a few steps after the gate opened: yielded points,
sliding and sticking wall nodes, inertia and convection) and on the fill, the matrix-free
action of `solver.linear = "krylov"` passes a Taylor test against the residual, and it
equals dolfinx's assembled matrix of the same form applied to the same vector, Dirichlet
rows (the fill's closed gate) included.
"""
import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import pytest
from mpi4py import MPI

from hopper_fenicsx import compat, load_scene, run_scene
from hopper_fenicsx.solver import StepSolver

pytestmark = pytest.mark.parallel

COARSE = ["geometry.mesh_size=0.1", "solver.linear=krylov", "output.xdmf=false",
          "output.figures=false"]


@pytest.fixture(scope="module", params=["discharge", "fill"])
def step_solver(request, shared_dir, comm):
    """A solver set up for the step after the scene's last one, from its committed state."""
    extra = ["time.t_end=0.01", "output.times=[]"] if request.param == "discharge" else \
        ["time.t_end=0.3", "output.times=[]"]
    scene = load_scene(request.param, COARSE + extra)
    problem = run_scene(scene, shared_dir / request.param, comm, quiet=True).problem
    dt = scene.time.dt
    problem.set_time(float(problem.ctx.time.value) + dt, dt)
    solver = StepSolver(problem, force_scale=problem.weight())
    yield problem, solver
    solver.destroy()


def smooth_field(problem, scale: float):
    """A deterministic velocity field (the same on any partition), zero on Dirichlet dofs."""
    w = dolfinx.fem.Function(problem.ctx.V)
    w.interpolate(lambda X: np.vstack([scale * np.sin(3 * X[0] + 1) * np.cos(2 * X[1]),
                                       scale * np.cos(2 * X[0]) * np.sin(X[1] + 0.5)]))
    vec = compat.petsc_vec(w).copy()
    compat.set_bc(vec, problem.bcs)
    return vec


def state(problem, solver):
    """The iterate the Jacobian is taken at: v^n plus a flow-sized perturbation."""
    x = compat.petsc_vec(problem.v_n).copy()
    speed = max(problem.comm.allreduce(np.abs(problem.v_n.x.array).max(initial=0.0),
                                       op=MPI.MAX), 1e-3)
    x.axpy(1.0, smooth_field(problem, 0.5 * speed))
    compat.set_bc(x, problem.bcs)
    return x, speed


def residual(solver, x):
    b = x.duplicate()
    solver._residual(solver.snes, x, b)
    return b


def jacobian_at(solver, x):
    solver._have_jacobian = False  # assemble the matrix too, at this very iterate
    solver._norms = []
    solver._jacobian(solver.snes, x, solver.operator, solver.A)


def test_action_is_the_derivative_of_the_residual(step_solver):
    problem, solver = step_solver
    x, speed = state(problem, solver)
    w = smooth_field(problem, speed)
    f0 = residual(solver, x)
    jacobian_at(solver, x)
    jw = x.duplicate()
    solver.operator.mult(w, jw)
    # Small enough that no point crosses a yield-surface edge or a stick/slip switch.
    remainders, steps = [], [6.25e-5 / 4 ** k for k in range(4)]
    for eps in steps:
        shifted = x.copy()
        shifted.axpy(eps, w)
        r = residual(solver, shifted)
        r.axpy(-1.0, f0)
        first_order = r.norm()
        r.axpy(-eps, jw)
        remainders.append(r.norm() / first_order)  # relative to the first-order change
    remainders = np.array(remainders)
    # The exact derivative: the relative remainder falls like eps (its absolute value like
    # eps^2), a factor 4 for each factor 4 in eps; the frozen, elastic or floored tangent
    # leaves it flat (measured: 7e-6 at every eps with the floor of the factorised matrix).
    rates = np.log(remainders[:-1] / remainders[1:]) / np.log(4)
    assert remainders[-1] < 1e-7
    assert rates.min() > 0.8


def test_action_equals_the_assembled_matrix(step_solver):
    problem, solver = step_solver
    x, speed = state(problem, solver)
    residual(solver, x)
    jacobian_at(solver, x)
    w = smooth_field(problem, speed)
    free, assembled = w.duplicate(), w.duplicate()
    solver.operator.mult(w, free)
    matrix = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(problem.exact_jacobian),
                                               problem.bcs)
    matrix.assemble()
    matrix.mult(w, assembled)
    matrix.destroy()
    scale = assembled.norm()
    assembled.axpy(-1.0, free)
    assert assembled.norm() < 1e-10 * scale
    # Dirichlet rows are identity in both: a unit vector on a fixed dof comes back as is.
    if problem.bcs:
        fixed = solver.operator.getPythonContext().fixed
        probe = w.duplicate()
        probe.set(0.0)
        probe.array_w[fixed] = 1.0
        image = probe.duplicate()
        solver.operator.mult(probe, image)
        assert np.allclose(image.array_r[fixed], 1.0)
        total = problem.comm.allreduce(len(fixed))
        assert total > 0

"""The Jacobian the solver applies is the residual's derivative.

Two operators are tested, each on a flowing state (a coarse discharge a few steps after the
gate opened: yielded points on the plane, the edges and the apex, sliding and sticking wall
nodes, inertia and convection) and on the fill (quasi-static, the closed gate's Dirichlet
rows): the assembled matrix of full Newton (`solver.jacobian = "newton"`, the default) and
the matrix-free action of `solver.linear = "krylov"`. Both pass a Taylor test against the
residual (remainder O(eps^2)); the one documented exception is the quasi-static Newton
matrix at apex points, where the return map's derivative is zero and the matrix carries a
small elastic floor instead (MohrCoulombMaterial.TANGENT_FLOOR): that test switches the
floor's indicator off to show that nothing else differs.
"""
import dataclasses

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import pytest
from mpi4py import MPI

from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.numerics.step import StepSolver
from hopper_fenicsx.platform import compat

pytestmark = pytest.mark.parallel

COARSE = ["geometry.mesh_size=0.1", "output.xdmf=false", "output.figures=false"]


# By case: the scene and its settings. The B-bar cases (solver.volumetric = "cell_mean":
# each cell's mean volumetric strain, whose Jacobian adds the cell-mean products of
# model.volumetric to the matrix and the action): the plane discharge, and the round 3-D
# silo, coarse, a few steps after its gate opened.
CASES = {"discharge": ("discharge", ["time.t_end=0.01", "output.times=[]"]),
         "fill": ("fill", ["time.t_end=0.3", "output.times=[]"]),
         "discharge_cell_mean": ("discharge", ["time.t_end=0.01", "output.times=[]",
                                               "solver.volumetric=cell_mean"]),
         "discharge_3d_cell_mean": ("discharge_3d", [
             "geometry.mesh_size=0.3", "time.t_end=0.006", "output.times=[]",
             "solver.volumetric=cell_mean"])}


@pytest.fixture(scope="module", params=list(CASES))
def committed(request, shared_dir, comm):
    """A problem set up for the step after the scene's last one, from its committed state."""
    name, extra = CASES[request.param]
    scene = load_scene(name, COARSE + extra)
    problem = run_scene(scene, shared_dir / request.param, comm, quiet=True).problem
    dt = scene.time.dt
    problem.set_time(float(problem.ctx.time.value) + dt, dt)
    return problem


@pytest.fixture(params=["newton", "krylov"])
def step_solver(request, committed):
    """The solver of either operator on the committed problem. "newton": the operator is
    the assembled matrix; "krylov" (frozen matrix as preconditioner): the exact action."""
    problem = committed
    spec = problem.scene.solver
    mode = {"newton": dict(jacobian="newton", linear="direct"),
            "krylov": dict(jacobian="frozen", linear="krylov")}[request.param]
    problem.scene = problem.scene.replace(solver=dataclasses.replace(spec, **mode))
    solver = StepSolver(problem, problem.scene.solver, force_scale=problem.measures.weight())
    yield problem, solver
    solver.destroy()
    problem.scene = problem.scene.replace(solver=spec)


def smooth_field(problem, scale: float):
    """A deterministic velocity field (the same on any partition), zero on Dirichlet dofs."""
    w = dolfinx.fem.Function(problem.ctx.V)
    if problem.mesh.geometry.dim == 2:
        w.interpolate(lambda X: np.vstack([scale * np.sin(3 * X[0] + 1) * np.cos(2 * X[1]),
                                           scale * np.cos(2 * X[0]) * np.sin(X[1] + 0.5)]))
    else:
        w.interpolate(lambda X: np.vstack([scale * np.sin(3 * X[0] + 1) * np.cos(2 * X[2]),
                                           scale * np.cos(2 * X[1]) * np.sin(X[2] + 0.5),
                                           scale * np.sin(2 * X[2] - X[0]) * np.cos(X[1])]))
    vec = compat.petsc_vec(w).copy()
    compat.set_bc(vec, problem.bcs)
    return vec


def state(problem, solver, amplitude: float = 0.5):
    """The iterate the Jacobian is taken at: v^n plus a flow-sized perturbation."""
    x = compat.petsc_vec(problem.v_n).copy()
    speed = max(problem.comm.allreduce(np.abs(problem.v_n.x.array).max(initial=0.0),
                                       op=MPI.MAX), 1e-3)
    x.axpy(1.0, smooth_field(problem, amplitude * speed))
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


def taylor_remainders(solver, x, w):
    """|F(x + eps w) - F(x) - eps J w| / |F(x + eps w) - F(x)| for eps = 6.25e-5 / 4^k."""
    f0 = residual(solver, x)
    jacobian_at(solver, x)
    jw = x.duplicate()
    solver.operator.mult(w, jw)
    # Small enough that no point crosses a yield-surface edge or a stick/slip switch.
    remainders = []
    for eps in [6.25e-5 / 4 ** k for k in range(4)]:
        shifted = x.copy()
        shifted.axpy(eps, w)
        r = residual(solver, shifted)
        r.axpy(-1.0, f0)
        first_order = r.norm()
        r.axpy(-eps, jw)
        remainders.append(r.norm() / first_order)  # relative to the first-order change
    return np.array(remainders)


def composition(problem, comm):
    """Global counts of the iterate's return-map regions and of sliding/stuck wall nodes."""
    from hopper_fenicsx.materials import return_map as material
    region = problem.material._result.region
    counts = {name: comm.allreduce(int(np.sum(region == code))) for name, code in
              (("elastic", material.ELASTIC), ("plane", material.PLANE),
               ("edge", material.EDGE_COMPRESSION), ("apex", material.APEX))}
    counts["edge"] += comm.allreduce(int(np.sum(region == material.EDGE_EXTENSION)))
    walls = [b for b in problem.boundaries if hasattr(b, "_nodal_return")]
    slipping = np.concatenate([b._nodal_return()[1] for b in walls])
    counts["sliding"] = comm.allreduce(int(slipping.sum()))
    counts["stuck"] = comm.allreduce(int((~slipping).sum()))
    return counts


def test_jacobian_is_the_derivative_of_the_residual(step_solver, comm):
    """At three iterates (perturbations 0.3, 0.5 and 0.7 of the flow speed): a point that
    happens to lie within eps of a switch (yield, apex, stick/slip) crosses it, and the
    remainder stays flat until eps is below that distance, then falls to rounding (seen
    once, at 0.5: 6e-4 down to eps = 4e-6, 1e-9 below). That is the state's accident,
    not the Jacobian's error, which would leave the remainder flat at every eps: so every
    iterate must end below 1e-7, and two of the three must show the clean rate at all eps."""
    problem, solver = step_solver
    clean = 0
    for amplitude in (0.3, 0.5, 0.7):
        rates, remainders, counts = taylor_rates(problem, solver, comm, amplitude)
        assert remainders[-1] < 1e-7, (amplitude, remainders)
        clean += rates.min() > 0.8
    assert clean >= 2, (rates, remainders, counts)


def taylor_rates(problem, solver, comm, amplitude):
    x, speed = state(problem, solver, amplitude)
    w = smooth_field(problem, speed)
    quasi_static_matrix = problem.scene.loading.quasi_static and not solver.krylov
    if quasi_static_matrix:
        # The documented exception: switch the apex floor's indicator off after the
        # tangent update, so that the matrix is the exact derivative everywhere else.
        material = problem.material
        update = material.update_tangent

        def without_floor():
            update()
            material.apex.x.array[:] = 0.0
        material.update_tangent = without_floor
    try:
        remainders = taylor_remainders(solver, x, w)
    finally:
        if quasi_static_matrix:
            del material.update_tangent
    counts = composition(problem, comm)
    # The state exercises the branches: elastic, the plane of the yield surface, the apex
    # (the outlet and the free surface of the discharge), and both friction branches. (The
    # edges, a set of measure zero in plane strain, are Taylor-tested point by point in
    # test_material.py.)
    assert counts["plane"] > 0 and counts["elastic"] > 0 and counts["sliding"] > 0 \
        and counts["stuck"] > 0, counts
    if problem.scene.name == "discharge":
        assert counts["apex"] > 0, counts
    # The exact derivative: the relative remainder falls like eps (its absolute value like
    # eps^2), a factor 4 for each factor 4 in eps; a frozen, elastic or floored tangent
    # leaves it flat (measured: 4e-6 at every eps with the apex floor in the discharge).
    rates = np.log(remainders[:-1] / remainders[1:]) / np.log(4)
    return rates, remainders, counts


def test_apex_floor_is_the_only_inexactness_of_the_quasi_static_matrix(committed, comm):
    """With the floor in, the fill's Newton matrix misses the derivative by the floor's
    stiffness at the apex points (a flat remainder), which is why the test above takes it
    out; a dynamic scene's matrix has no floor at all."""
    problem = committed
    spec = problem.scene.solver
    problem.scene = problem.scene.replace(
        solver=dataclasses.replace(spec, jacobian="newton", linear="direct"))
    solver = StepSolver(problem, problem.scene.solver, force_scale=problem.measures.weight())
    try:
        x, speed = state(problem, solver)
        remainders = taylor_remainders(solver, x, smooth_field(problem, speed))
        apex = composition(problem, comm)["apex"]
    finally:
        solver.destroy()
        problem.scene = problem.scene.replace(solver=spec)
    if problem.scene.loading.quasi_static and apex > 0:
        assert remainders[-1] > 1e-6  # flat: the floor's own contribution
    else:
        assert problem.material.floor == 0.0 or apex == 0
        assert remainders[-1] < 1e-7


def test_action_equals_the_assembled_matrix(step_solver):
    problem, solver = step_solver
    if not solver.krylov:
        pytest.skip("the matrix-free action exists in the krylov mode")
    x, speed = state(problem, solver)
    residual(solver, x)
    jacobian_at(solver, x)
    w = smooth_field(problem, speed)
    free, assembled = w.duplicate(), w.duplicate()
    solver.operator.mult(w, free)
    matrix = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(problem.exact_jacobian),
                                               problem.bcs)
    matrix.assemble()
    if problem.volumetric is not None:
        problem.volumetric.add_to(matrix)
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

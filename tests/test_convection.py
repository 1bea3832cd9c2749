"""The stress-history convection s* = s - dt v.grad s (first-order upwind, pointwise convex
form): a uniform state stays uniform, a pulse moves with the flow without new extrema while
the scheme's Courant number is <= 1, and nothing happens without flow. The parallel tests
compare the result on COMM_WORLD with the same problem solved on COMM_SELF on every rank."""
import numpy as np
import pytest
from mpi4py import MPI

N = 32  # unit square, N x N squares cut in two
DEGREE = 2  # history quadrature degree of a P2 velocity
AMPLITUDE = np.array([-3.0, -1.5, -2.0, 0.7])  # pulse amplitude of [xx, yy, zz, xy]
BACKGROUND = 1.0
X0, RADIUS = np.array([0.3, 0.3]), 0.15  # pulse centre and radius (about 5 cells)
FLOW = np.array([1.0, 0.5])
T_END = 0.25  # about 9 cell widths of travel


def uniform_flow(x):
    return np.vstack([np.full(x.shape[1], FLOW[0]), np.full(x.shape[1], FLOW[1])])


def rotation(x):
    return np.vstack([-(x[1] - 0.5), x[0] - 0.5])


def compression(x):  # not divergence-free: inflow on the left and the top
    return np.vstack([x[0] ** 2 + 0.1, -x[1]])


class Problem:
    """A unit-square mesh on `comm`, P2 velocity, 4-value history of DEGREE, its convection,
    the physical position of every quadrature point and a form for the field's integral."""

    def __init__(self, comm, flow):
        import dolfinx.fem
        import dolfinx.mesh
        import ufl
        from petsc4py import PETSc

        from hopper_fenicsx.platform import compat
        from hopper_fenicsx.model.convection import StressConvection

        self.comm, self.time = comm, 0.0
        self.mesh = dolfinx.mesh.create_unit_square(comm, N, N)
        self.Q = compat.quadrature_space(self.mesh, DEGREE, 4)
        self.velocity = dolfinx.fem.Function(compat.vector_space(self.mesh, 2))
        self.velocity.interpolate(flow)
        self.dt = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(1.0))
        self.convection = StressConvection(self.mesh, self.Q, self.velocity, self.dt, DEGREE)
        x = ufl.SpatialCoordinate(self.mesh)
        position = dolfinx.fem.Expression(ufl.as_vector([x[0], x[1], 0 * x[0], 0 * x[0]]),
                                          compat.quadrature_points(self.mesh, DEGREE))
        self.points = compat.quadrature_values(position, self.Q)[:, :2]
        self.owned = self.Q.dofmap.index_map.size_local
        self.field = dolfinx.fem.Function(self.Q)
        dx = ufl.dx(domain=self.mesh,
                    metadata={"quadrature_degree": DEGREE, "quadrature_scheme": "default"})
        self._integrals = [dolfinx.fem.form(self.field[j] * dx) for j in range(4)]

    def set_cfl(self, target: float) -> None:
        """dt such that max_K theta_K = target (theta is linear in dt)."""
        self.dt.value = 1.0
        self.dt.value = target / self.convection.cfl()

    def pulse(self) -> np.ndarray:
        """A smooth cos^2 bump of RADIUS on BACKGROUND, one amplitude per component."""
        r2 = np.sum((self.points - X0) ** 2, axis=1) / RADIUS ** 2
        bump = np.where(r2 < 1, np.cos(0.5 * np.pi * np.sqrt(np.minimum(r2, 1.0))) ** 2, 0.0)
        return BACKGROUND + bump[:, None] * AMPLITUDE

    def extrema(self, values):
        owned = values[:self.owned]
        top, bottom = np.empty(owned.shape[1]), np.empty(owned.shape[1])
        self.comm.Allreduce(owned.max(axis=0), top, op=MPI.MAX)
        self.comm.Allreduce(owned.min(axis=0), bottom, op=MPI.MIN)
        return top, bottom

    def integral(self, values) -> np.ndarray:
        import dolfinx.fem
        self.field.x.array[:] = values.ravel()
        return np.array([self.comm.allreduce(dolfinx.fem.assemble_scalar(f), op=MPI.SUM)
                         for f in self._integrals])

    def peak(self, values, component: int) -> np.ndarray:
        """Where sign(amplitude) * (s - background) is largest, over all ranks. Points within
        1e-9 of the peak (the points of one cell are equal once a cell is fully replaced, at
        CFL 1) are averaged, so the answer does not depend on the dof order."""
        signed = np.sign(AMPLITUDE[component]) * (values[:self.owned, component] - BACKGROUND)
        gathered = self.comm.allgather((signed, self.points[:self.owned]))
        signed = np.concatenate([g[0] for g in gathered])
        points = np.concatenate([g[1] for g in gathered])
        top = signed >= signed.max() - 1e-9 * abs(AMPLITUDE[component])
        return points[top].mean(axis=0)


def run_pulse(comm, target_cfl, steps=None):
    """The pulse carried by the uniform flow to T_END (or for `steps` steps): (problem, final
    values, the largest growth of any component's max or fall of its min in one step)."""
    problem = Problem(comm, uniform_flow)
    problem.set_cfl(target_cfl)
    values = problem.pulse()
    top, bottom = problem.extrema(values)
    worst, t, step = -np.inf, 0.0, 0
    while (t < T_END * (1 - 1e-12)) if steps is None else (step < steps):
        values = problem.convection.apply(values)
        t, step = t + float(problem.dt.value), step + 1
        new_top, new_bottom = problem.extrema(values)
        worst = max(worst, np.max(new_top - top), np.max(bottom - new_bottom))
        top, bottom = new_top, new_bottom
    problem.time = t
    return problem, values, worst


@pytest.mark.parallel
@pytest.mark.parametrize("flow", [uniform_flow, rotation, compression])
def test_uniform_stress_stays_uniform(comm, flow):
    problem = Problem(comm, flow)
    problem.set_cfl(1.0)
    state = np.array([-2.0e4, -3.0e4, -2.5e4, 4.0e3])
    values = np.tile(state, (len(problem.points), 1))
    for _ in range(40):
        values = problem.convection.apply(values)
    drift = np.max(np.abs(values - state)) / np.max(np.abs(state))
    assert comm.allreduce(drift, op=MPI.MAX) < 1e-12
    if comm.size > 1:  # theta, hence dt, does not depend on the partition
        serial = Problem(MPI.COMM_SELF, flow)
        serial.set_cfl(1.0)
        assert abs(float(serial.dt.value) / float(problem.dt.value) - 1) < 1e-12


@pytest.mark.parallel
def test_courant_number_of_uniform_flow(comm):
    """Both kinds of triangle of the unit square take in h |v| dt through their boundary for
    v = (1, 0.5), so theta = 2 dt / h everywhere."""
    problem = Problem(comm, uniform_flow)
    problem.dt.value = 0.01
    assert problem.convection.active
    assert abs(problem.convection.cfl() / (2 * 0.01 * N) - 1) < 1e-12


@pytest.mark.parallel
@pytest.mark.parametrize("target_cfl", [0.5, 1.0])
def test_pulse_moves_with_the_flow_without_new_extrema(comm, target_cfl):
    problem, values, worst = run_pulse(comm, target_cfl)
    # Convex combination: no step raises a max or lowers a min (beyond rounding).
    assert worst < 1e-12 * np.max(np.abs(AMPLITUDE))
    # The peak of every component is where the flow has carried the centre.
    expected = X0 + FLOW * problem.time
    diameter = np.sqrt(2) / N
    peaks = np.array([problem.peak(values, j) for j in range(4)])
    assert np.max(np.linalg.norm(peaks - expected, axis=1)) < diameter
    # The pulse is smeared but still there: at least a quarter of the amplitude remains.
    top, bottom = problem.extrema(values)
    height = np.where(AMPLITUDE > 0, top - BACKGROUND, BACKGROUND - bottom)
    assert np.all(height > 0.25 * np.abs(AMPLITUDE))
    if comm.size > 1:
        # Ghost points of the result equal their owners' values.
        problem.field.x.array[:] = values.ravel()
        problem.field.x.scatter_forward()
        assert np.max(np.abs(problem.field.x.array - values.ravel())) < 1e-14
        serial, serial_values, serial_worst = run_pulse(MPI.COMM_SELF, target_cfl)
        assert serial.time == pytest.approx(problem.time, rel=1e-14)
        for a, b in zip(problem.extrema(values), serial.extrema(serial_values)):
            assert np.max(np.abs(a - b)) < 1e-10
        integral, serial_integral = problem.integral(values), serial.integral(serial_values)
        assert np.max(np.abs(integral - serial_integral)) < 1e-10
        serial_peaks = np.array([serial.peak(serial_values, j) for j in range(4)])
        assert np.max(np.abs(peaks - serial_peaks)) < 1e-10


@pytest.mark.parallel
def test_courant_number_above_one_overshoots(comm):
    """At theta = 2 the weight 1 - theta of a point's own value is -1: new extrema appear
    at once and grow (the bound that the tests above rely on is not just a formality)."""
    problem, values, worst = run_pulse(comm, 2.0, steps=10)
    assert worst > np.max(np.abs(AMPLITUDE))
    top, bottom = problem.extrema(values)
    assert np.max(top - (BACKGROUND + np.maximum(AMPLITUDE, 0))) > 10 * np.max(np.abs(AMPLITUDE))


@pytest.mark.parallel
def test_no_flow_changes_nothing(comm):
    problem = Problem(comm, lambda x: np.zeros((2, x.shape[1])))
    convection = problem.convection
    assert not convection.active
    assert convection.cfl() == 0.0
    values = problem.pulse() * np.pi
    out = convection.apply(values)
    assert out is not values and out.shape == values.shape
    assert out.tobytes() == values.tobytes()
    # A flow on one rank only makes the convection active on all of them.
    if comm.rank == 0:
        problem.velocity.x.array[0] = 1e-3
    assert convection.active

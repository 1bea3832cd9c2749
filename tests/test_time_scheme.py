"""The time integrators (`time.scheme`, model/time_scheme.py): BDF2's weights, and both
schemes' observed order on a case with a closed form.

The case: a column (0.2 m x 1 m) between frictionless walls, free at the top, set moving
in its fundamental mode v_y = V sin(pi y / 2H) with no gravity, so that it rings as a damped
oscillator: rho q'' + (4/3) mu k^2 q' + M k^2 q = 0 (M the constrained modulus, k = pi / 2H;
the Newtonian part 2 mu dev(d) has (4/3) mu along y). The walls' penalty is raised to 1e4
(E / h): the default 100's compliance shifts the frequency by 0.3% on this mesh, at first
order in h (3.2%, 1.6%, 0.8% of the velocity at h 0.1, 0.05, 0.025; 1e4: 0.05%).
"""
import numpy as np
import pytest
import ufl

from hopper_fenicsx import run_scene
from hopper_fenicsx.model.time_scheme import step_weights
from hopper_fenicsx.scene.spec import scene_from_dict

pytestmark = pytest.mark.parallel

V0, E, NU, RHO, MU, H, W = 1e-3, 1e6, 0.3, 1500.0, 1000.0, 1.0, 0.2
T_END = 0.25
STEPS = (0.004, 0.002, 0.001, 0.0005)
REFERENCE_DT = 0.000125


def test_bdf2_weights_integrate_a_quadratic_exactly_on_uneven_steps():
    """x = x_base + dt_eff x'(t + dt) is exact for x = t^2 whatever the step ratio (BDF2
    is exact for quadratics); the first step (no previous level) is backward Euler."""
    assert step_weights("bdf2", 0.1, 0.0).dt_eff == 0.1
    assert step_weights("backward_euler", 0.1, 0.05).previous == 0.0
    ratio_one = step_weights("bdf2", 0.3, 0.3)
    assert (ratio_one.dt_eff, ratio_one.current, ratio_one.previous) == pytest.approx(
        (0.2, 4 / 3, -1 / 3))
    for dt_previous, dt in ((0.1, 0.05), (0.05, 0.1), (0.1, 0.17)):
        t0, t1 = 0.3, 0.3 + dt_previous
        t2 = t1 + dt
        w = step_weights("bdf2", dt, dt_previous)
        assert w.current + w.previous == pytest.approx(1.0)
        x = lambda t: 1.0 + 0.5 * t + 2.0 * t * t  # noqa: E731
        assert w.current * x(t1) + w.previous * x(t0) + w.dt_eff * (0.5 + 4 * t2) \
            == pytest.approx(x(t2), rel=1e-13)


def column(scheme: str, dt: float):
    return scene_from_dict({
        "name": "column",
        "mesh": {"polygon": [[0, 0], [W, 0], [W, H], [0, H]],
                 "edges": ["bottom", "right", "top", "left"], "size": 0.1},
        # Mohr-Coulomb with a cohesion no stress reaches: the return map's path, elastic.
        "material": {"model": "mohr_coulomb", "E": E, "nu": NU, "phi": 30.0, "psi": 0.0,
                     "c": 1e6, "rho": RHO, "viscosity": MU},
        "loading": {"gravity": 0.0, "quasi_static": False},
        "initial": {"velocity": [0, f"{V0} * sin(pi * y / {2 * H})"]},
        "time": {"dt": dt, "t_end": T_END, "scheme": scheme},
        "solver": {"penalty": 1e4},
        "output": {"xdmf": False, "figures": False, "times": [T_END]},
        "boundaries": {"bottom": {"kind": "slip"}, "left": {"kind": "symmetry"},
                       "right": {"kind": "slip"}, "top": {"kind": "traction"}},
    })


def modal_amplitudes(problem) -> tuple[float, float]:
    """The velocity's and the stress history's projections on the mode, over the column:
    int v_y sin(k y) dx / (V0 W H / 2) and int s_yy cos(k y) dx (Pa m^2)."""
    k = np.pi / (2 * H)
    y = ufl.SpatialCoordinate(problem.mesh)[1]
    with problem.committed_state():
        dx = problem.ctx.dx
        velocity = problem.assemble_total(problem.v_n[1] * ufl.sin(k * y) * dx)
        stress = problem.assemble_total(problem.material.stress(problem.ctx)[1]
                                        * ufl.cos(k * y) * dx)
    return velocity / (V0 * W * H / 2), stress


def closed_form(t: float) -> tuple[float, float]:
    """The damped mode's velocity amplitude (of V0) and its elastic stress's projection."""
    M = E * (1 - NU) / ((1 + NU) * (1 - 2 * NU))
    k = np.pi / (2 * H)
    omega = np.sqrt(M / RHO) * k
    decay = (4 / 3) * MU * k * k / RHO / 2
    damped = np.sqrt(omega ** 2 - decay ** 2)
    velocity = np.exp(-decay * t) * (np.cos(damped * t) - decay / damped * np.sin(damped * t))
    # The history's s_yy is the elastic M du/dy (the viscous part is the rate law's),
    # u = q(t) sin(k y) with q = int V0 velocity dt: its cos(k y) projection M k q W H / 2.
    displacement = V0 * np.exp(-decay * t) * np.sin(damped * t) / damped
    return velocity, M * k * displacement * W * H / 2


@pytest.fixture(scope="module")
def amplitudes(shared_dir):
    out = {}
    for scheme in ("backward_euler", "bdf2"):
        for dt in (*STEPS, *((REFERENCE_DT,) if scheme == "bdf2" else ())):
            result = run_scene(column(scheme, dt), shared_dir / f"column-{scheme}-{dt}",
                               quiet=True)
            out[(scheme, dt)] = modal_amplitudes(result.problem)
    return out


def test_the_reference_is_the_closed_form(amplitudes):
    """BDF2 at dt = 1.25e-4 rings as the damped oscillator: velocity and stress within
    0.2% of their amplitudes (the space and wall errors; BDF2's own is ~1e-4 here)."""
    velocity, stress = amplitudes[("bdf2", REFERENCE_DT)]
    exact_velocity, exact_stress = closed_form(T_END)
    M = E * (1 - NU) / ((1 + NU) * (1 - 2 * NU))
    stress_scale = M * np.pi / (2 * H) * V0 / (np.sqrt(M / RHO) * np.pi / (2 * H)) * W * H / 2
    assert abs(velocity - exact_velocity) < 2e-3, (velocity, exact_velocity)
    assert abs(stress - exact_stress) < 2e-3 * stress_scale, (stress, exact_stress)


@pytest.mark.parametrize("scheme, low, high", [("backward_euler", 0.8, 1.2),
                                               ("bdf2", 1.8, 2.3)])
def test_observed_order(amplitudes, scheme, low, high):
    """Against the reference: the error of both modal amplitudes falls at the scheme's
    order over the last halvings of dt. Measured (velocity / stress): backward Euler 0.67,
    0.83, 0.92 / -; BDF2 2.02, 2.05, 2.09 / 1.64, 1.90, 2.03 (from omega dt = 0.19 at
    dt 0.004, where backward Euler damps the mode by 2% a step, pre-asymptotic)."""
    reference = np.array(amplitudes[("bdf2", REFERENCE_DT)])
    errors = np.array([np.abs(np.array(amplitudes[(scheme, dt)]) - reference)
                       for dt in STEPS])
    orders = np.log2(errors[:-1] / errors[1:])
    last = orders[-1] if scheme == "backward_euler" else orders[-2:]
    assert np.all((low <= last) & (last <= high)), orders

"""The mu(I) rate law (materials/mu_i.py, docs/mu-i.md).

- point level: eta against mu(I), the bounded form against the naive (mu(I) - mu_s) p /
  gamma_eq, p clipped at 0 in tension (the floor), the UFL law against its NumPy twin;
- the consistent derivative: a Taylor test of the assembled stress term's UFL Jacobian
  (second-order remainder) at a slow, a moderate and a fast point of a yielded state;
- the must-show: a homogeneous plane-strain shear cell (no gravity, an isotropic in-plane
  confinement of 1 kPa, then simple shear prescribed on every edge) gives tau / p = mu(I)
  within 1% for I from 1e-3 to 1, tau and p read off the lid's reaction; the same cell with
  the Newtonian law at viscosity 0 gives the Mohr-Coulomb part's mu_s = sin(phi);
- the axisymmetric form: at points of a meridian section with a hoop rate v_r / r, the law
  against a hand computation of gamma_eq, dev d and eta (a point-level check);
- the scene checks: an unknown or out-of-range parameter is a SceneError naming it.
"""
import math

import numpy as np
import pytest
from mpi4py import MPI

from hopper_fenicsx import run_scene, scene_from_dict
from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.materials import interface, mu_i
from hopper_fenicsx.outputs.io import read_csv
from hopper_fenicsx.scene.tables import MaterialSpec

D, RHO_S, I_0 = 0.53e-3, 2450.0, 0.279  # the defaults (Jop et al. 2006)
PHI = 30.0
MU_S = math.sin(math.radians(PHI))
MU_2 = MU_S + 0.26
P = 1000.0  # the shear cell's confining pressure, Pa

pytestmark = pytest.mark.parallel


def law(**parameters):
    spec = MaterialSpec(model="mohr_coulomb", phi=PHI, viscous="mu_i",
                        viscous_parameters=parameters)
    return interface.rate_law_for(spec)


# --- point level ----------------------------------------------------------------------

def test_defaults_are_jop_2006_and_newtonian_stays_the_default():
    assert MaterialSpec().viscous == "newtonian"
    assert interface.rate_law_class("newtonian").__name__ == "Newtonian"
    m = law()
    assert (m.mu_s, m.I_0, m.grain_size, m.grain_density) == pytest.approx(
        (MU_S, I_0, D, RHO_S), rel=1e-12)
    assert m.mu_2 == pytest.approx(MU_S + 0.26, rel=1e-12)
    assert m.floor_viscosity == pytest.approx(1600.0 * D * math.sqrt(9.81 * D), rel=1e-12)
    assert law(solid_fraction=0.6).grain_density == pytest.approx(1600.0 / 0.6)


@pytest.mark.parametrize("I", [1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0])
def test_eta_gives_mu_of_I(I):
    """eta gamma_dot + mu_s p = mu(I) p in simple shear, the bounded form = the naive one."""
    p = 2000.0
    rate = I * math.sqrt(p / RHO_S) / D
    eta = mu_i.excess_viscosity(rate, p, MU_S, MU_2, I_0, D, RHO_S)
    mu = MU_S + (MU_2 - MU_S) / (I_0 / I + 1)  # the form
    assert (mu_i.mu_of_I(I, MU_S, MU_2, I_0)) == pytest.approx(mu, rel=1e-13)
    assert (eta * rate + MU_S * p) / p == pytest.approx(mu, rel=1e-12)
    naive = (mu - MU_S) * p / rate
    assert eta == pytest.approx(naive, rel=1e-12)
    assert mu_i.inertial_number(rate, p, D, RHO_S) == pytest.approx(I, rel=1e-13)


def test_eta_is_bounded_at_rest_and_floored_in_tension():
    p = 2000.0
    at_rest = mu_i.excess_viscosity(0.0, p, MU_S, MU_2, I_0, D, RHO_S)
    assert np.isfinite(at_rest)
    assert at_rest == pytest.approx((MU_2 - MU_S) * D * math.sqrt(RHO_S * p) / I_0, rel=1e-12)
    floor = law().floor_viscosity
    tension = np.array([[100.0, 50.0, 80.0, 10.0]])  # every principal stress tensile
    assert mu_i.pressure(tension)[0] == 0.0
    at_rest = mu_i.equivalent_rate(np.zeros((1, 4)))  # RATE_FLOOR
    assert at_rest[0] == mu_i.RATE_FLOOR
    eta = mu_i.excess_viscosity(at_rest, mu_i.pressure(tension), MU_S, MU_2, I_0, D, RHO_S,
                                floor)
    assert eta[0] == floor
    # p is the Mohr-Coulomb one, -(s_1 + s_3) / 2, the hoop (zz) stress an extreme or not
    states = np.array([[-1000.0, -1000.0, -900.0, 300.0], [-1000.0, -1000.0, -200.0, 300.0]])
    assert mu_i.pressure(states) == pytest.approx([1000.0, 0.5 * (200.0 + 1300.0)])


# --- the UFL law on one cell: its values and its derivative ----------------------------

class PointContext:
    """The part of the forms' FormContext the law reads: a mesh, a committed stress (a
    Constant 4-vector here) and the strain-rate vector, plane or axisymmetric."""

    def __init__(self, mesh, stress, axisymmetric=False):
        import dolfinx.fem
        import ufl
        from petsc4py import PETSc
        self.mesh = mesh
        self.stress_n = dolfinx.fem.Constant(mesh, PETSc.ScalarType(stress))
        self.radius = ufl.SpatialCoordinate(mesh)[0] if axisymmetric else None

    def strain_vector(self, v):
        from hopper_fenicsx.model import forms
        return forms.strain_vector(v, self.radius)


def one_cell(x0=0.0):
    import dolfinx.mesh
    return dolfinx.mesh.create_rectangle(MPI.COMM_SELF, [[x0, 0.0], [x0 + 0.1, 0.1]], [1, 1])


def yielded(p):
    """A state at the Mohr-Coulomb yield of simple shear: s_xx = s_yy = -p, s_xy = mu_s p."""
    return [-p, -p, -p, MU_S * p]


@pytest.mark.parametrize("I", [1e-4, 0.05, 1.0], ids=["slow", "yielded", "fast"])
def test_taylor_the_jacobian_is_the_derivative(I):
    """|F(v + h dv) - F(v) - h J(v) dv| falls as h^2: the UFL Jacobian is consistent."""
    import dolfinx.fem
    import dolfinx.fem.petsc
    import ufl

    from hopper_fenicsx.model import forms
    from hopper_fenicsx.platform import compat
    mesh = one_cell()
    V = compat.vector_space(mesh, 2)
    v, w, trial = dolfinx.fem.Function(V), ufl.TestFunction(V), ufl.TrialFunction(V)
    ctx = PointContext(mesh, yielded(P))
    m = law()
    dx = ufl.dx(metadata={"quadrature_degree": 2})
    F = forms.stress_power(m.stress(ctx, v), w) * dx
    residual, jacobian = dolfinx.fem.form(F), dolfinx.fem.form(ufl.derivative(F, v, trial))
    rate = I * math.sqrt(P / RHO_S) / D
    v.interpolate(lambda x: np.vstack([rate * x[1], 0.0 * x[0]]))
    rng = np.random.default_rng(1)
    base = v.x.array + 0.2 * rate * 0.1 * rng.standard_normal(v.x.array.size)
    direction = rate * 0.1 * rng.standard_normal(v.x.array.size)

    def assemble(values):
        v.x.array[:] = values
        return dolfinx.fem.petsc.assemble_vector(residual).array.copy()

    F0 = assemble(base)
    A = dolfinx.fem.petsc.assemble_matrix(jacobian)
    A.assemble()
    Jdv = A.convert("dense").getDenseArray() @ direction
    assert np.all(np.isfinite(F0)) and np.all(np.isfinite(Jdv))
    hs = [0.02 * 2.0 ** -k for k in range(5)]
    first = [np.linalg.norm(assemble(base + h * direction) - F0) for h in hs]
    second = [np.linalg.norm(assemble(base + h * direction) - F0 - h * Jdv) for h in hs]
    orders = np.log2(np.array(second[:-1]) / np.array(second[1:]))
    assert np.all(orders > 1.9), (orders, second)
    assert second[-1] < 1e-2 * first[-1]  # J dv is the change itself, not a part of it


def test_at_rest_and_in_tension_the_law_is_finite():
    """v = 0 (gamma_eq -> RATE_FLOOR) and a tensile history (p -> 0): F, J finite, eta the floor."""
    import dolfinx.fem
    import dolfinx.fem.petsc
    import ufl

    from hopper_fenicsx.model import forms
    from hopper_fenicsx.platform import compat
    mesh = one_cell()
    V = compat.vector_space(mesh, 2)
    v, w, trial = dolfinx.fem.Function(V), ufl.TestFunction(V), ufl.TrialFunction(V)
    for stress in ([100.0, 50.0, 80.0, 10.0], yielded(P)):
        m, ctx = law(), PointContext(mesh, stress)
        F = forms.stress_power(m.stress(ctx, v), w) * ufl.dx(metadata={"quadrature_degree": 2})
        A = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(ufl.derivative(F, v, trial)))
        A.assemble()
        assert np.all(np.isfinite(A.convert("dense").getDenseArray()))
        assert np.all(np.isfinite(dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(F)).array))
    v.interpolate(lambda x: np.vstack([100.0 * x[1], 0.0 * x[0]]))
    ctx = PointContext(mesh, [100.0, 50.0, 80.0, 10.0])
    values, _ = point_values(law().stress(ctx, v), mesh)
    assert values[:, 3] == pytest.approx(law().floor_viscosity * 100.0, rel=1e-12)


def point_values(expression, mesh):
    import dolfinx.fem

    from hopper_fenicsx.platform import compat
    points = compat.quadrature_points(mesh, 2)
    values = compat.eval_expression(dolfinx.fem.Expression(expression, points), mesh,
                                    np.arange(mesh.topology.index_map(2).size_local,
                                              dtype=np.int32))
    return values.reshape(-1, 4), points


@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
def test_the_law_by_hand(axisymmetric):
    """The UFL law at the quadrature points against a hand computation: v = (a r + c, g r)
    has d_rr = a, d_zz = 0, d_rz = g / 2 and the hoop rate h = v_r / r = a + c / r in an
    axisymmetric section (h = 0 in plane strain): dev d = d - (a + h) / 3 (1, 1, 1, 0),
    gamma_eq^2 = 2 dev d : dev d = (4 / 3) (a^2 - a h + h^2) + g^2; p of a committed
    stress whose hoop component is the minor principal stress."""
    import dolfinx.fem
    import ufl

    from hopper_fenicsx.platform import compat
    mesh = one_cell(x0=1.0)  # a section at r in [1, 1.1]
    V = compat.vector_space(mesh, 2)
    v = dolfinx.fem.Function(V)
    a, c, g = 30.0, 20.0, 200.0
    v.interpolate(lambda x: np.vstack([a * x[0] + c, g * x[0]]))
    stress = [-1200.0, -800.0, -1500.0, 150.0]
    m = law()
    values, _ = point_values(m.stress(PointContext(mesh, stress, axisymmetric), v), mesh)
    r, _ = point_values(ufl.as_vector([ufl.SpatialCoordinate(mesh)[0]] * 4), mesh)
    hoop = a + c / r[:, 0] if axisymmetric else np.zeros(len(r))
    d = np.column_stack([np.full(len(r), a), np.zeros(len(r)), hoop, np.full(len(r), g / 2)])
    dev = d - np.outer((a + hoop) / 3, [1, 1, 1, 0])
    rate = np.sqrt(2 * ((dev[:, :3] ** 2).sum(axis=1) + 2 * dev[:, 3] ** 2))
    assert rate == pytest.approx(np.sqrt(4 / 3 * (a * a - a * hoop + hoop ** 2) + g * g),
                                 rel=1e-12)
    # principal stresses: in-plane -1000 +- sqrt(200^2 + 150^2) = -750, -1250; hoop -1500
    p = -(-750.0 + -1500.0) / 2
    assert mu_i.pressure(np.array([stress]))[0] == pytest.approx(p, rel=1e-12)
    eta = (MU_2 - MU_S) * p * D / (I_0 * math.sqrt(p / RHO_S) + rate * D)
    mu = mu_i.mu_of_I(rate * D / math.sqrt(p / RHO_S), MU_S, MU_2, I_0)
    assert eta * rate == pytest.approx((mu - MU_S) * p, rel=1e-9)
    expected = 2 * eta[:, None] * dev
    assert values == pytest.approx(expected, rel=1e-8)
    twin = mu_i.viscous_stress(d, np.array([stress] * len(r)), m)
    assert twin == pytest.approx(expected, rel=1e-8)


# --- the shear cell (the must-show) ------------------------------------------------------

H = 0.1  # the cell's side, m
E, NU = 1e7, 0.3
STEPS, CONFINE = 40, 3  # shear steps of strain 2.5e-4 each after the confining steps


def shear_cell(I: float, material: dict) -> dict:
    """A square cell confined in CONFINE steps by v = -a (x, y) to an in-plane pressure P
    (elastic: sigma_xx = sigma_yy = -P), then sheared by v = (gamma_dot y, 0), both on every
    edge: the flow is homogeneous, gamma_dot set so that I = gamma_dot d / sqrt(P / rho_s)."""
    rate = I * math.sqrt(P / RHO_S) / D
    dt = 2.5e-4 / rate
    lam, G = E * NU / ((1 + NU) * (1 - 2 * NU)), E / (2 * (1 + NU))
    a = P / (2 * (lam + G)) / (CONFINE * dt)
    switch, t_end = (CONFINE + 0.5) * dt, (CONFINE + STEPS) * dt
    value = [f"where(t < {switch!r}, {-a!r} * x, {rate!r} * y)",
             f"where(t < {switch!r}, {-a!r} * y, 0.0)"]
    return {
        "name": "shear_cell",
        "mesh": {"polygon": [[0, 0], [H, 0], [H, H], [0, H]],
                 "edges": ["bottom", "right", "top", "left"], "size": H / 2},
        "material": {"model": "mohr_coulomb", "E": E, "nu": NU, "phi": PHI, "psi": 0.0,
                     "c": 0.0, **material},
        "loading": {"gravity": 0.0, "quasi_static": True},
        "solver": {"step_viscosity": 0.0},  # its dashpot would add 3e-2 E dt gamma_dot
        "time": {"dt": dt, "t_end": t_end},
        "output": {"xdmf": False, "figures": False, "times": [t_end]},
        "boundaries": {name: {"kind": "velocity", "value": value}
                       for name in ("bottom", "right", "top", "left")},
    }


def lid(tmp_path, name, data):
    """(tau, p, gamma_dot) of the lid's reaction at the end: tau = Fx / L, p = -Fy / L."""
    comm = MPI.COMM_WORLD
    folder = comm.bcast(str(tmp_path / name) if comm.rank == 0 else None)
    result = run_scene(scene_from_dict(data), folder, comm, quiet=True)
    rows = comm.bcast(read_csv(result.directory / "reactions.csv") if comm.rank == 0 else None)
    top = [r for r in rows if r["boundary"] == "top"][-1]
    return float(top["Fx"]) / H, -float(top["Fy"]) / H, result


SHEAR_CELL_I = [1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0]


@pytest.mark.parametrize("I", SHEAR_CELL_I)
def test_shear_cell_gives_mu_of_I(tmp_path, I):
    tau, p, result = lid(tmp_path, f"mu-i-{I}", shear_cell(I, {"viscous": "mu_i"}))
    assert "viscous" in result.summary["terms"]
    assert p == pytest.approx(P, rel=1e-3)  # the confinement held
    rate = I * math.sqrt(P / RHO_S) / D
    measured_I = mu_i.inertial_number(rate, p, D, RHO_S)
    expected = mu_i.mu_of_I(measured_I, MU_S, MU_2, I_0)
    assert tau / p == pytest.approx(expected, rel=1e-2)
    assert tau / p == pytest.approx(expected, rel=1e-5)  # what it achieves (docs/mu-i.md)


def test_shear_cell_without_the_law_gives_mu_s(tmp_path):
    """The Mohr-Coulomb part alone (Newtonian at viscosity 0): tau / p = sin(phi), psi = 0."""
    tau, p, _ = lid(tmp_path, "mc", shear_cell(0.1, {"viscosity": 0.0}))
    assert tau / p == pytest.approx(MU_S, rel=1e-5)


# --- the scene checks ----------------------------------------------------------------------

@pytest.mark.parametrize("parameters, field", [
    ({"mu": 0.5}, "material.viscous_parameters.mu"),
    ({"mu_2": 0.4}, "material.viscous_parameters.mu_2"),  # <= mu_s = 0.5
    ({"mu_s": 0.38}, "material.viscous_parameters.mu_s"),  # sin(30 deg) = 0.5
    ({"I_0": 0.0}, "material.viscous_parameters.I_0"),
    ({"grain_size": -1e-3}, "material.viscous_parameters.grain_size"),
    ({"grain_density": 1000.0}, "material.viscous_parameters.grain_density"),  # < rho
    ({"solid_fraction": 1.2}, "material.viscous_parameters.solid_fraction"),
    ({"solid_fraction": 0.6, "grain_density": 2450.0},
     "material.viscous_parameters.solid_fraction"),
])
def test_bad_parameters_name_the_field(parameters, field):
    with pytest.raises(SceneError, match=field.replace(".", r"\.")):
        MaterialSpec(model="mohr_coulomb", phi=PHI, viscous="mu_i",
                     viscous_parameters=parameters)


def test_a_given_mu_s_is_checked_against_phi():
    phi = math.degrees(math.asin(0.38))
    spec = MaterialSpec(model="mohr_coulomb", phi=phi, viscous="mu_i",
                        viscous_parameters={"mu_s": 0.38, "mu_2": 0.64})
    m = interface.rate_law_for(spec)
    assert (m.mu_s, m.mu_2) == pytest.approx((0.38, 0.64))


def test_pruning_and_explain_name_the_law():
    from hopper_fenicsx import load_scene
    from hopper_fenicsx.model import pruning
    scene = load_scene("discharge", ["material.viscous=mu_i"])
    piece = pruning.plan(scene).piece("viscous")
    assert piece.needed and "mu(I)" in piece.what and "mu_i" in piece.reason


def test_explain_names_the_law(capsys):
    """run.py discharge --set material.viscous=mu_i --explain (coarse): the law, its
    parameters and its floor are stated, and the viscous term is built."""
    from hopper_fenicsx.cli.main import main
    status = main(["discharge", "--explain", "--set=material.viscous=mu_i",
                   "--set=geometry.mesh_size=0.2"])
    out = capsys.readouterr().out
    if MPI.COMM_WORLD.rank == 0:
        assert status == 0
        line = [t for t in out.splitlines() if t.startswith("rate law:")]
        assert line and "mu_i" in line[0] and "mu_s = sin(phi) = 0.5" in line[0]
        assert "floor material.viscosity = 1000 Pa s" in line[0]
        assert "  viscous" in out.splitlines()


# --- the axisymmetric flow case: a triaxial cell ----------------------------------------

R1, R2 = 0.1, 0.2  # the section's radii, m (off the axis), height H


def triaxial_cell(I: float, material: dict) -> dict:
    """An axisymmetric annular cell (r in [R1, R2], z in [0, H]) confined in CONFINE steps
    by v = -b (r, z) to an isotropic 3-D pressure P (the hoop rate -b too: elastic, exactly
    isotropic), then compressed axially at constant volume by v = (a r, -2 a z): d = (a, -2a,
    a) in (r, z, hoop), gamma_eq = sqrt(12) a, a homogeneous flow whose hoop rate v_r / r is
    a real part of the law. Psi = 0 keeps the 3-D mean at -P, so at the Mohr-Coulomb corner
    s_rr = s_hoop = -p (1 - sin phi), s_zz = -p (1 + sin phi) with p = 3 P / (3 - sin phi)."""
    p = 3 * P / (3 - MU_S)
    rate = I * math.sqrt(p / RHO_S) / D  # gamma_eq
    a, dt = rate / math.sqrt(12), 2.5e-4 / rate
    b = P / (E / (1 - 2 * NU)) / (CONFINE * dt)  # 3 K e = P
    switch, t_end = (CONFINE + 0.5) * dt, (CONFINE + STEPS) * dt
    data = shear_cell(I, material)
    data.update(name="triaxial_cell", geometry={"model": "axisymmetric"},
                time={"dt": dt, "t_end": t_end},
                output={"xdmf": False, "figures": False, "times": [t_end]})
    data["mesh"]["polygon"] = [[R1, 0], [R2, 0], [R2, H], [R1, H]]
    value = [f"where(t < {switch!r}, {-b!r} * x, {a!r} * x)",
             f"where(t < {switch!r}, {-b!r} * y, {-2 * a!r} * y)"]
    for spec in data["boundaries"].values():
        spec["value"] = value
    return data


def triaxial_stresses(tmp_path, name, data):
    """(s_rr, s_zz) of the outer wall's and the lid's reactions (totals, 2 pi around)."""
    comm = MPI.COMM_WORLD
    folder = comm.bcast(str(tmp_path / name) if comm.rank == 0 else None)
    result = run_scene(scene_from_dict(data), folder, comm, quiet=True)
    rows = comm.bcast(read_csv(result.directory / "reactions.csv") if comm.rank == 0 else None)
    end = max(r["time"] for r in rows)
    last = {r["boundary"]: r for r in rows if r["time"] == end}
    return (float(last["right"]["Fx"]) / (2 * math.pi * R2 * H),
            float(last["top"]["Fy"]) / (math.pi * (R2 ** 2 - R1 ** 2)))


@pytest.mark.parametrize("I", [1e-3, 0.1, 1.0])
def test_axisymmetric_triaxial_cell(tmp_path, I):
    """The known answer: (s_rr - s_zz) / 2 = [mu_s + (sqrt(3) / 2) (mu(I) - mu_s)] p,
    p = 3 P / (3 - sin phi): the law adds 2 eta dev d with eta gamma_eq = (mu(I) - mu_s) p,
    whose largest shear stress is 3 eta a = (sqrt(3) / 2) eta gamma_eq in this flow (the
    Mohr-Coulomb part's is mu_s p); the 3-D mean stays -P (dev d carries no mean)."""
    s_rr, s_zz = triaxial_stresses(tmp_path, f"triaxial-{I}", triaxial_cell(I, {
        "viscous": "mu_i"}))
    p = 3 * P / (3 - MU_S)
    assert (2 * s_rr + s_zz) / 3 == pytest.approx(-P, rel=1e-5)
    mu = mu_i.mu_of_I(I, MU_S, MU_2, I_0)
    expected = MU_S + math.sqrt(3) / 2 * (mu - MU_S)
    assert (s_rr - s_zz) / (2 * p) == pytest.approx(expected, rel=1e-5)


def test_axisymmetric_triaxial_cell_without_the_law(tmp_path):
    """The Mohr-Coulomb part alone: (s_rr - s_zz) / 2 = sin(phi) p at the corner."""
    s_rr, s_zz = triaxial_stresses(tmp_path, "triaxial-mc", triaxial_cell(0.1, {
        "viscosity": 0.0}))
    assert (s_rr - s_zz) / -(s_rr + s_zz) == pytest.approx(MU_S, rel=1e-5)


def test_a_short_discharge_runs_with_the_law(tmp_path):
    """The dynamic path (inertia, stress transport, the dynamic step viscosity against the
    law's floor): a coarse discharge's first steps converge with material.viscous = mu_i."""
    from hopper_fenicsx import load_scene
    scene = load_scene("discharge", ["material.viscous=mu_i", "material.viscosity=0",
                                     "geometry.mesh_size=0.2", "time.t_end=0.006",
                                     "output.times=[0.006]", "output.xdmf=false",
                                     "output.figures=false"])
    comm = MPI.COMM_WORLD
    folder = comm.bcast(str(tmp_path / "discharge") if comm.rank == 0 else None)
    result = run_scene(scene, folder, comm, quiet=True)
    assert "viscous" in result.summary["terms"]
    rows = comm.bcast(read_csv(result.directory / "history.csv") if comm.rank == 0 else None)
    steps = [r for r in rows if r["time"] > 0]
    assert steps and all(r["converged"] > 0 for r in steps)

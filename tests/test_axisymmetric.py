"""The round silo (geometry.model = "axisymmetric") against closed forms: the filled bin's
Janssen pressure with the round bin's hydraulic radius D/4, its weight and equilibrium, and
Lame's thick-walled cylinder under internal pressure through a general (polygon) scene.
The operator's convergence rates are in test_elastic_operator.py."""
import numpy as np
import pytest
from mpi4py import MPI

from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.outputs.io import read_csv
from hopper_fenicsx.model.state import quadrature_point_coordinates
from hopper_fenicsx.silo.references import janssen_pressure
from hopper_fenicsx.scene.spec import scene_from_dict

pytestmark = pytest.mark.parallel

FILL_END = 1.0


@pytest.fixture(scope="module")
def round_fill(shared_dir, comm):
    scene = load_scene("fill", ["geometry.model=axisymmetric", "output.xdmf=false"])
    result = run_scene(scene, shared_dir / "round_fill", comm, quiet=True)
    rows = read_csv(result.directory / "wall_pressure.csv")
    return scene, result, rows


def test_the_axis_is_a_symmetry_line_without_being_named():
    scene = load_scene("fill", ["geometry.model=axisymmetric"])
    assert scene.boundaries["symmetry"].kind == "symmetry"


def test_round_bin_weight_and_equilibrium(round_fill):
    """The weight is rho g 2 pi times the section's first moment of area, int r dA:
    R^2 / 2 over the bin's fill height, H (r0^2 + r0 R + R^2) / 6 over the cone (outlet
    radius r0), exact under the r-weighted rule."""
    scene, result, _ = round_fill
    geometry = scene.geometry
    R, r0, H = geometry.bin_width / 2, geometry.outlet_width / 2, geometry.hopper_height
    moment = R ** 2 / 2 * geometry.fill_height + H * (r0 ** 2 + r0 * R + R ** 2) / 6
    assert result.summary["weight"] == pytest.approx(1600 * 9.81 * 2 * np.pi * moment, rel=1e-10)
    assert result.summary["equilibrium_error"] < 5e-3


def test_janssen_on_the_round_bin_wall(round_fill):
    scene, _, rows = round_fill
    geometry, material = scene.geometry, scene.material
    assert geometry.hydraulic_radius == pytest.approx(geometry.bin_width / 4)
    wall = [r for r in rows if r["wall"] == "bin_wall" and abs(r["time"] - FILL_END) < 1e-9]
    y = np.array([r["y"] for r in wall])
    p = np.array([r["p_n"] for r in wall])
    depth = geometry.top_y - y
    band = ((depth >= 0.25 * geometry.fill_height - 1e-9)
            & (depth <= 0.75 * geometry.fill_height + 1e-9))
    assert band.sum() >= 20
    mu_w = scene.boundaries["bin_wall"].mu_w
    janssen = janssen_pressure(depth[band], material.rho, scene.loading.gravity,
                               geometry.hydraulic_radius, mu_w, material.lateral_pressure_ratio)
    error = np.abs(p[band] - janssen) / janssen
    assert error.max() < 0.10, f"worst {error.max():.3f}"
    # The plane bin's B/2 would be another curve: the round bin is not read as a plane one.
    plane = janssen_pressure(depth[band], material.rho, scene.loading.gravity,
                             geometry.bin_width / 2, mu_w, material.lateral_pressure_ratio)
    assert np.abs(p[band] - plane).max() > 0.10 * plane.min()


# --- Lame: a thick-walled cylinder under internal pressure -----------------------------------
A_IN, B_OUT, LENGTH, PRESSURE, E, NU = 0.5, 1.0, 0.25, 1.0e5, 1.0e8, 0.3


def lame(r):
    """(sigma_r, sigma_theta, sigma_z) of the plane-strain thick cylinder (tension
    positive): sigma_r = A - B / r^2, sigma_theta = A + B / r^2, sigma_z = 2 nu A."""
    A = PRESSURE * A_IN ** 2 / (B_OUT ** 2 - A_IN ** 2)
    B = A * B_OUT ** 2
    return A - B / r ** 2, A + B / r ** 2, 2 * NU * A + 0 * r


def cylinder_scene(base_dir):
    return scene_from_dict({
        "name": "lame",
        "mesh": {"polygon": [[A_IN, 0.0], [B_OUT, 0.0], [B_OUT, LENGTH], [A_IN, LENGTH]],
                 "edges": ["bottom", "outer", "top", "inner"], "size": 0.05},
        "geometry": {"model": "axisymmetric"},
        "material": {"model": "elastic", "E": E, "nu": NU, "rho": 1000.0},
        "loading": {"gravity": 0.0, "ramp_time": 0.0},
        "time": {"dt": 1.0, "t_end": 1.0},
        "output": {"xdmf": False, "figures": False},
        # The ends slide on rigid plates (plane strain along the axis), the outside is free.
        "boundaries": {"bottom": {"kind": "slip"}, "top": {"kind": "slip"},
                       "inner": {"kind": "traction", "pressure": PRESSURE}},
    }, base_dir=str(base_dir))


def test_lame_thick_cylinder(shared_dir, comm):
    """The stress at every stress point within 1% of the largest stress, each of the three
    components; the hoop stress at the bore (where it is largest) within 1% of its own."""
    result = run_scene(cylinder_scene(shared_dir), shared_dir / "lame", comm, quiet=True)
    problem = result.problem
    points = quadrature_point_coordinates(problem)
    stress = problem.ctx.stress_n.x.array.reshape(-1, 4)[:len(points)]
    r = points[:, 0]
    sigma_r, sigma_t, sigma_z = lame(r)
    scale = float(np.max(np.abs(sigma_t)))
    for computed, exact in ((stress[:, 0], sigma_r), (stress[:, 2], sigma_t),
                            (stress[:, 1], sigma_z)):
        worst = comm.allreduce(float(np.max(np.abs(computed - exact), initial=0.0)),
                               op=MPI.MAX)
        assert worst < 0.01 * scale, f"worst {worst / scale:.4f} of the largest stress"
    assert abs(stress[:, 3]).max(initial=0.0) < 0.01 * scale  # no shear
    bore = r < A_IN + 0.02
    if bore.any():
        error = np.abs(stress[bore, 2] - sigma_t[bore]) / np.abs(sigma_t[bore])
        assert error.max() < 0.01


def test_round_discharge_balances_momentum(shared_dir, comm):
    """The gate opens on the round fill: the supports carry the weight less the rate of
    momentum, both of the whole silo (2 pi around), to the solver's tolerance; and the
    outlet's flux is 2 pi int r rho v.n."""
    scene = load_scene("discharge", ["geometry.model=axisymmetric", "time.t_end=0.02",
                                     "output.times=[]", "output.xdmf=false",
                                     "output.figures=false"])
    result = run_scene(scene, shared_dir / "round_discharge", comm, quiet=True)
    assert result.summary["equilibrium_error"] < 1e-8
    problem = result.problem
    import dolfinx.fem
    import ufl
    ctx = problem.ctx
    r = ufl.SpatialCoordinate(problem.mesh)[0]
    measure = ctx.ds("outlet", weighted=False)
    flux = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(
        2 * np.pi * r * scene.material.rho * ufl.dot(problem.v, ctx.normal) * measure)),
        op=MPI.SUM)
    assert flux > 0
    assert problem.measures.mass_flux("outlet") == pytest.approx(flux, rel=1e-12)


def test_round_fill_design_report(round_fill):
    """The report's bin filling ratios are what Janssen predicts for them: the fill follows
    Janssen with its elastic K = nu / (1 - nu), EN takes K = 1.1 (1 - sin phi), so the
    ratio over a zone is the two Janssen pressures' (within the fill's 10% band of the
    Janssen test); the hopper has no closed form to hold it to."""
    from hopper_fenicsx.silo import design
    from hopper_fenicsx.silo import references
    scene, result, rows = round_fill
    text = (result.directory / "report.md").read_text()
    assert "conical hopper (S = 2)" in text and "this run does not discharge" in text
    assert (result.directory / "figures" / "design.png").exists()
    check = design.DesignCheck(scene, rows)
    g, m = scene.geometry, scene.material
    for zone in check.zones():
        if zone.wall != "bin_wall" or zone.name == "upper third":
            continue
        y = np.linspace(zone.y_low, zone.y_high, 50)
        janssen = [references.janssen_pressure(g.top_y - y, m.rho, 9.81, g.hydraulic_radius,
                                               0.4, K).mean()
                   for K in (m.lateral_pressure_ratio, check.K)]
        assert zone.filling_ratio == pytest.approx(janssen[0] / janssen[1], rel=0.10)
        assert np.isnan(zone.computed_discharge)

"""The friction wall in three dimensions, through the whole run (scene, mesh file, solver,
wall stations, reactions), with the default solver settings: a box on a 35 degree incline
whose fall line runs 30 degrees off the x axis, the box itself turned 25 degrees on the
slope, so that neither the fall line nor the box's edges lie along a mesh or coordinate
axis. Sliding (mu_w = 0.4 < tan 35), it must go straight down the fall line at
g (sin a - mu_w cos a) with the friction mu_w N against it; held (mu_w = 0.8), it must stay
at rest carrying its weight. A return of the tangential traction component by component (a
square instead of a disk) would push the box off the fall line."""
# The sliding box falls with inertia from rest; the held one is loaded quasi-statically,
# gravity ramped over 1 s, as the plane incline of test_robustness is.
SLIDING = {"loading": "ramp_time = 0.0\nquasi_static = false", "dt": 0.01, "t_end": 0.3}
HELD = {"loading": "ramp_time = 1.0", "dt": 0.25, "t_end": 2.0}
import math

import numpy as np
import pytest

from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.outputs.io import read_csv

pytestmark = pytest.mark.parallel

SLOPE, AZIMUTH, TURN = 35.0, 30.0, 25.0  # degrees
LENGTH, WIDTH, HEIGHT, RHO = 0.2, 0.12, 0.1, 1600.0

SCENE = """name = "incline_3d"
description = "A box on a 35 degree incline, its fall line 30 degrees off x"
[mesh]
file = "block.msh"
[material]
model = "elastic"
E = 5.0e7
nu = 0.3
[loading]
gravity = 9.81
{loading}
[time]
dt = {dt}
t_end = {t_end}
[output]
xdmf = false
figures = false
times = [{t_end}]
[boundaries.wall]
kind = "friction"
mu_w = {mu_w}
[boundaries.free]
kind = "traction"
"""


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def slope_frame():
    """(fall line, cross-slope, outward normal of the slope) in world coordinates (z up)."""
    tilt = _rz(math.radians(AZIMUTH)) @ _ry(math.radians(SLOPE))
    return tilt[:, 0], tilt[:, 1], tilt[:, 2]


def write_block_mesh(path):
    """The box, tilted onto the slope: its face on the slope is `wall`, the rest `free`."""
    import gmsh
    rotation = _rz(math.radians(AZIMUTH)) @ _ry(math.radians(SLOPE)) @ _rz(math.radians(TURN))
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("block")
        occ = gmsh.model.occ
        box = occ.addBox(0, 0, 0, LENGTH, WIDTH, HEIGHT)
        affine = np.zeros((3, 4))
        affine[:, :3] = rotation
        occ.affineTransform([(3, box)], list(affine.ravel()))
        occ.synchronize()
        wall, free = [], []
        for dim, tag in gmsh.model.getEntities(2):
            centre = rotation.T @ np.array(occ.getCenterOfMass(dim, tag))
            (wall if abs(centre[2]) < 1e-9 else free).append(tag)
        for dim, tags, tag, name in ((3, [box], 1, "block"), (2, wall, 1, "wall"),
                                     (2, free, 2, "free")):
            gmsh.model.addPhysicalGroup(dim, tags, tag)
            gmsh.model.setPhysicalName(dim, tag, name)
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.05)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.model.mesh.generate(3)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()


def run(shared_dir, comm, mu_w, case, tag, solver=""):
    """The box's run in `shared_dir / tag`; `solver`: a [solver] table's lines."""
    folder = shared_dir / tag
    if comm.rank == 0:
        folder.mkdir()
        write_block_mesh(folder / "block.msh")
        text = SCENE.format(mu_w=mu_w, **case)
        (folder / "scene.toml").write_text(text + (f"[solver]\n{solver}\n" if solver else ""))
    comm.Barrier()
    scene = load_scene(str(folder / "scene.toml"))
    result = run_scene(scene, folder / "out", comm, quiet=True)
    wall = [r for r in read_csv(result.directory / "wall_pressure.csv") if r["wall"] == "wall"]
    reaction = {r["boundary"]: r for r in read_csv(result.directory / "reactions.csv")}["wall"]
    history = read_csv(result.directory / "history.csv")
    return result, wall, reaction, history


def test_box_slides_straight_down_the_fall_line(shared_dir, comm):
    result, wall, reaction, history = run(shared_dir, comm, 0.4, SLIDING, "slide")
    fall, across, normal = slope_frame()
    a, mu_w = math.radians(SLOPE), 0.4
    acceleration = 9.81 * (math.sin(a) - mu_w * math.cos(a))
    weight = result.summary["weight"]
    assert weight == pytest.approx(RHO * 9.81 * LENGTH * WIDTH * HEIGHT, rel=1e-9)
    assert all(r["slip"] == 1 for r in wall)
    # The stations' tangent is the wall's meridian, up the fall line on a plane.
    v_t = np.array([r["v_t"] for r in wall])
    assert np.mean(v_t) == pytest.approx(-acceleration * SLIDING["t_end"], rel=2e-3)
    # No motion across the slope: the kinetic energy is all the fall line's.
    mass = RHO * LENGTH * WIDTH * HEIGHT
    assert history[-1]["kinetic_energy"] == pytest.approx(
        0.5 * mass * np.mean(v_t) ** 2, rel=2e-3)
    force = np.array([reaction["Fx"], reaction["Fy"], reaction["Fz"]])
    assert force @ normal == pytest.approx(weight * math.cos(a), rel=2e-3)
    # Friction mu_w N straight up the fall line, nothing across it.
    assert -force @ fall == pytest.approx(mu_w * force @ normal, rel=2e-3)
    assert abs(force @ across) < 1e-4 * weight
    assert reaction["F_tangential"] == pytest.approx(mu_w * reaction["F_normal"], rel=2e-3)


def test_box_held_by_friction_stays_at_rest(shared_dir, comm):
    result, wall, reaction, _ = run(shared_dir, comm, 0.8, HELD, "rest")
    fall, across, normal = slope_frame()
    a = math.radians(SLOPE)
    weight = result.summary["weight"]
    force = np.array([reaction["Fx"], reaction["Fy"], reaction["Fz"]])
    # It carries its weight, to the solver's tolerance (atol 1e-5 of the force scale).
    assert force == pytest.approx([0.0, 0.0, weight], abs=2e-5 * weight)
    assert -force @ fall == pytest.approx(weight * math.sin(a), rel=2e-5)
    assert abs(force @ across) < 2e-5 * weight
    # mu_w = 0.8 > tan 35 = 0.70: held, the friction fully mobilised at few nodes if any
    # (an edge of the box, where the pressure drops), and nothing moves.
    assert np.mean([r["slip"] for r in wall]) < 0.25
    assert -force @ fall < 0.9 * 0.8 * force @ normal
    assert max(abs(r["v_t"]) for r in wall) < 1e-12


@pytest.mark.parametrize("preconditioner", ["gamg", "ml"])
def test_multigrid_slides_the_box_as_the_lu_does(shared_dir, comm, preconditioner):
    """GMRES with algebraic multigrid (the six modes as near-nullspace) along the sliding
    box's Newton path, built from the Jacobian with the friction limit frozen (its slip
    branch, mu_w k s n^T, makes diagonal entries of the Jacobian itself negative): GAMG (both
    Debians) with its finest level smoothed by SOR, and ML where PETSc has it (Debian 12).
    Every step converges at the LU's step length in the LU's iterations, in at most 100
    GMRES iterations an iteration on average (measured: GAMG 51 on one rank, 54 on two; ML
    23 and 26; a single GAMG solve on two ranks can run to its cap of 200, GAMG's parallel
    aggregation varying from run to run), to the LU's velocities. Before: GAMG's Chebyshev/Jacobi
    levels, and ML on the Jacobian itself, brought no solve below 1e-6 in 200 iterations,
    and the run failed in its first steps; GAMG on the Jacobian itself took up to 200 on
    two ranks."""
    from petsc4py import PETSc
    if preconditioner == "ml" and not PETSc.Sys.hasExternalPackage("ml"):
        pytest.skip("this PETSc has no ML")
    direct, wall, _, history = run(shared_dir, comm, 0.4, SLIDING, f"slide_lu_{preconditioner}",
                                   'linear = "direct"')
    amg, amg_wall, _, amg_history = run(shared_dir, comm, 0.4, SLIDING,
                                        f"slide_{preconditioner}",
                                        f'linear = "amg"\npetsc = "-pc_type {preconditioner}"')
    assert amg.summary["linear_solver"] == "amg"
    assert amg.summary["retries"] == 0
    assert [h["dt"] for h in amg_history] == [h["dt"] for h in history]
    assert amg.summary["iterations"] == direct.summary["iterations"]
    assert amg.summary["linear_iterations"] <= 100 * amg.summary["iterations"]
    v_t, amg_v_t = (np.array([r["v_t"] for r in w]) for w in (wall, amg_wall))
    assert np.abs(amg_v_t - v_t).max() <= 1e-6 * np.abs(v_t).max()

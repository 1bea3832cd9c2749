"""The 3-D discharge against its axisymmetric section within 3% (issue 29), a study: about
13 minutes on 2 ranks, so marked slow and kept out of the suite. It lives apart from
test_three_d_silos.py, whose tests are all marked parallel: `-m parallel` (make
test-parallel) would select it there.

    mpirun -n 2 /usr/bin/python3 -m pytest -q -m slow -p no:cacheprovider tests/test_three_d_discharge_study.py
"""
import pytest

from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.outputs.io import read_csv
from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL
from hopper_fenicsx.silo.wall_measures import depth_band_gaps


@pytest.mark.slow
def test_the_round_discharge_in_3d_carries_the_axisymmetric_wall_pressures(shared_dir, comm):
    """The issue's comparison (a study, -m slow: about 13 minutes on 2 ranks): the 3-D
    discharge scene and its axisymmetric section at the same mesh sizes (h = 0.15, a quarter
    of that at the outlet's rim and the transition's ring) and the same wall stick stiffness
    (B-bar's, 10 E / h), 3-D with B-bar (solver.volumetric = cell_mean, against the full
    form's volumetric locking at the outlet). At the fill and at each output time to 0.3 s
    of discharge, every depth band's mean of the facet means is the section's to 3% of the
    wall's largest (measured: 2.4% at most; docs/three-d.md)."""
    common = ["geometry.outlet_refinement=0.25", "solver.stick_penalty=10",
              "time.t_end=0.3", "output.times=[0.05, 0.1, 0.2, 0.3]",
              "output.xdmf=false", "output.figures=false"]
    rows, walls = {}, {}
    for model, extra in (("axisymmetric", []), ("3d", ["solver.volumetric=cell_mean"])):
        scene = load_scene("discharge_3d", [f"geometry.model={model}", *common, *extra])
        result = run_scene(scene, shared_dir / f"round-discharge-{model}", comm, quiet=True)
        assert result.summary["retries"] == 0
        rows[model] = read_csv(result.directory / "wall_pressure.csv")
        walls[model] = [scene.boundary_with_role(role) for role in (BIN_WALL, HOPPER_WALL)]
    assert walls["3d"] == walls["axisymmetric"]  # the walls by their role, whatever their names
    times = sorted({r["time"] for r in rows["3d"]})
    assert times[0] == 0.0 and times[-1] == pytest.approx(0.3)
    for t in times:
        for wall, bands in zip(walls["3d"], (8, 4)):
            section, solid = ([r for r in rows[m] if r["wall"] == wall
                               and abs(r["time"] - t) < 1e-9] for m in ("axisymmetric", "3d"))
            for low, _, count, _, _, gap in depth_band_gaps(solid, section, bands):
                assert count >= 20
                assert abs(gap) < 0.03, (t, wall, low, gap)

"""The flow pattern read off a discharge (flow_pattern.py): the paper's wedge hopper (30 deg,
mu_w = 0.4) discharges in mass flow, a flat rough one (60 deg, mu_w = 0.6) in funnel flow
with a stagnant zone along its wall; the wall's sliding share by station length."""
import numpy as np
import pytest

from hopper_fenicsx.silo import flow_pattern as fp
from hopper_fenicsx import load_scene, run_scene

def discharge(shared_dir, comm, name, overrides):
    scene = load_scene("discharge", overrides + ["time.t_end=0.1", "output.times=[]",
                                                 "output.xdmf=false", "output.figures=false"])
    return run_scene(scene, shared_dir / name, comm, quiet=True)


@pytest.mark.parallel
def test_the_paper_hopper_is_mass_flow(shared_dir, comm):
    result = discharge(shared_dir, comm, "mass_flow", [])
    flow = result.summary["flow_pattern"]
    assert flow["pattern"] == "mass flow"
    assert flow["wall_sliding_share"] == 1.0 and flow["stagnant_share"] == 0.0
    # The outlet's mean speed is its mass rate over rho b.
    assert flow["outlet_speed"] == pytest.approx(
        result.summary["final_discharge_rate"] / (1600 * 0.2), rel=1e-9)
    if comm.rank == 0:
        assert "**mass flow**" in (result.directory / "report.md").read_text()


@pytest.mark.parallel
def test_a_flat_rough_hopper_is_funnel_flow(shared_dir, comm):
    result = discharge(shared_dir, comm, "funnel_flow",
                       ["geometry.half_angle=60", "boundaries.hopper_wall.mu_w=0.6"])
    flow = result.summary["flow_pattern"]
    geometry = load_scene("discharge", ["geometry.half_angle=60"]).geometry
    assert flow["pattern"] == "funnel flow"
    assert flow["stagnant_share"] > 0.01
    assert flow["wall_sliding_share"] < 0.5
    # The dead zone sits on the wall, up to the transition: not a pocket at the outlet.
    assert flow["stagnant_y"][1] > 0.5 * geometry.transition_y


def row(x, s, y, v_t):
    return {"wall": "hopper_wall", "x": x, "s": s, "y": y, "v_t": v_t}


def test_wall_sliding_share_weighs_stations_by_length_and_skips_the_corners():
    # One wall, stations at s = 0, 1, 2, 3, 4: within 5% of its length from each end (the
    # stations at s = 0 and 4) are the corners; of the three inner stations (lengths
    # 0.5, 1, 0.5) the middle one is stuck.
    rows = [row(0.3, s, 1 - 0.1 * s, v) for s, v in
            zip(range(5), (0.0, 1.0, 0.001, 1.0, 0.0))]
    share, stuck = fp._wall_sliding(rows, "hopper_wall", threshold=0.01)
    assert share == pytest.approx(0.5)
    assert stuck == [pytest.approx(0.8), pytest.approx(0.8)]
    # Both sides of a full model are separate lines.
    mirrored = rows + [dict(r, x=-0.3, v_t=1.0) for r in rows]
    share, _ = fp._wall_sliding(mirrored, "hopper_wall", threshold=0.01)
    assert share == pytest.approx(0.75)
    assert np.allclose(fp._station_lengths(np.array([0.0, 1.0, 3.0])), [0.5, 1.5, 1.0])


def test_the_study_places_the_boundary_between_its_points(tmp_path):
    """The chart's computed boundary at each friction: the flattest mass-flow point and
    the steepest funnel-flow one; the Jenike cone bound beside it (60 - phi_w degrees at
    delta = 30: acos(1/2) = 60)."""
    from hopper_fenicsx.silo.references import jenike_conical_bound
    from hopper_fenicsx.studies import flow_pattern as study
    P = study.Point
    points = [P("axisymmetric", 20, 0.1, "mass flow"), P("axisymmetric", 45, 0.1, "mass flow"),
              P("axisymmetric", 60, 0.1, "funnel flow"), P("axisymmetric", 20, 0.6, "funnel flow"),
              P("axisymmetric", 45, 0.6, "funnel flow"), P("full", 60, 0.6, "stopped: step 3")]
    bounds = study.boundary_between(points, "axisymmetric")
    assert bounds[0.1] == (45, 60)
    assert np.isnan(bounds[0.6][0]) and bounds[0.6][1] == 20
    assert jenike_conical_bound(0.0, 30.0) == pytest.approx(60.0)
    assert jenike_conical_bound(0.4, 30.0) == pytest.approx(60.0 - np.degrees(np.arctan(0.4)))
    study.write_outputs(points, tmp_path)
    text = (tmp_path / "flow_pattern.md").read_text()
    assert "| cone (round) | 0.1 | 45 | 60 | 54.3 |" in text
    assert "stopped: step 3" in text and (tmp_path / "flow_pattern.png").exists()


def test_the_study_refuses_a_folder_in_use(tmp_path, capsys):
    from hopper_fenicsx.studies import main
    (tmp_path / "mine.txt").write_text("kept")
    assert main(["flow-pattern", "-o", str(tmp_path)]) == 2
    assert "-o" in capsys.readouterr().err
    assert (tmp_path / "mine.txt").read_text() == "kept"

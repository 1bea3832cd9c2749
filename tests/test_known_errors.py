"""A run of a studied scene states the study's errors for its mesh and step; a run of any
other scene (another material, wall, geometry) states none."""
import json

import pytest

from hopper_fenicsx import load_scene
from hopper_fenicsx.outputs.known_errors import KNOWN, build, fingerprint, lookup


def rows():
    base = {"completed": 1, "reference": 0, "degree": 2, "rtol": 1e-8}
    return [
        {**base, "family": "h", "mesh_size": 0.05, "dt": 0.002, "segment_normal": 0.13,
         "profile": 0.046},
        {**base, "family": "h", "mesh_size": 0.0175, "dt": 0.002, "reference": 1,
         "segment_normal": 0.0, "profile": 0.0},  # against itself: unknown
        {**base, "family": "dt", "mesh_size": 0.05, "dt": 0.002, "segment_normal": 0.068,
         "profile": 0.026},
        {**base, "family": "dt", "mesh_size": 0.05, "dt": 0.01, "completed": 0,
         "segment_normal": float("nan"), "profile": float("nan")},
        {**base, "family": "bdf2", "mesh_size": 0.05, "dt": 0.002, "segment_normal": 0.02,
         "profile": 0.011, "segment_normal_away": 0.017, "profile_away": 0.008,
         "transition": 0.019},
    ]


@pytest.fixture
def stored(tmp_path):
    known = build(load_scene("discharge"), rows(), "a test study",
                  lambda r, m: r.get(m, float("nan")))
    (tmp_path / "discharge.json").write_text(json.dumps(known))
    return tmp_path


def test_the_knobs_and_the_output_do_not_change_the_scene():
    same = ["geometry.mesh_size=0.025", "solver.degree=1", "time.dt=0.001", "time.t_end=0.3",
            "output.times=[0.1]", "solver.jacobian=frozen", "time.error_estimate=true"]
    assert fingerprint(load_scene("discharge", same)) == fingerprint(load_scene("discharge"))
    for other in ("material.E=6e7", "boundaries.bin_wall.mu_w=0.3", "geometry.half_angle=25",
                  "solver.penalty=50"):
        assert fingerprint(load_scene("discharge", [other])) != \
            fingerprint(load_scene("discharge")), other


def test_a_studied_run_states_the_studys_errors(stored):
    found = lookup(load_scene("discharge"), stored)
    assert found["spatial"]["segment_normal"] == 0.13 and found["spatial"]["at_dt"] == 0.002
    assert found["temporal"]["profile"] == 0.026 and found["study"] == "a test study"
    finest = lookup(load_scene("discharge", ["geometry.mesh_size=0.0175"]), stored)
    assert finest["spatial"] is None and finest["temporal"] is not None
    assert lookup(load_scene("discharge", ["geometry.mesh_size=0.03", "time.dt=0.01"]),
                  stored) is None
    assert lookup(load_scene("discharge", ["material.E=6e7"]), stored) is None
    assert lookup(load_scene("fill"), stored) is None


def test_each_time_scheme_states_its_own_temporal_error(stored):
    """The scheme is a study knob: a BDF2 run states the BDF2 line's temporal error (with
    the transition's segments apart), a backward Euler run backward Euler's."""
    second = lookup(load_scene("discharge", ["time.scheme=bdf2"]), stored)
    assert second["temporal"]["segment_normal"] == 0.02
    assert second["temporal"]["transition"] == 0.019
    assert second["spatial"]["segment_normal"] == 0.13  # the mesh's, at the study's scheme
    first = lookup(load_scene("discharge"), stored)
    assert first["temporal"]["segment_normal"] == 0.068 and "transition" not in first["temporal"]


def test_the_shipped_study_is_of_the_shipped_discharge():
    """The stored study's scene is today's built-in discharge: a change of its defaults must
    come with a new study (or the runs would state another scene's errors)."""
    found = lookup(load_scene("discharge"), KNOWN)
    assert found is not None and found["spatial"] and found["temporal"]


def test_the_round_silo_has_its_own_study():
    """The round silo (geometry.model = axisymmetric) is another scene with its own stored
    study (docs/work-precision/round): its run states that study's errors, not the plane
    one's (measured at mesh 0.05: segment forces 6.8% round against 13% plane)."""
    plane = lookup(load_scene("discharge"), KNOWN)
    round_ = lookup(load_scene("discharge", ["geometry.model=axisymmetric"]), KNOWN)
    assert round_ is not None and round_["spatial"] and round_["temporal"]
    assert round_["spatial"]["segment_normal"] != plane["spatial"]["segment_normal"]
    assert round_["spatial"]["segment_normal"] < 0.1  # the plane's: 0.13

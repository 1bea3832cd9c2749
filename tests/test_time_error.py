"""time.error_estimate: a run states its own time-discretisation error of the wall
pressures, from a companion at twice its step (hopper_fenicsx/outputs/time_error.py). The estimate
must track the error measured against a run at an eighth of the step, within a factor 3,
at every output time and for two steps; measured on 6d9c8c7's successor: ratios 0.62-1.54
on mesh_size 0.1."""
import numpy as np
import pytest

from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.outputs.time_error import WindowMeans
from hopper_fenicsx.silo.wall_measures import compare_profiles

pytestmark = pytest.mark.parallel

BASE = ["geometry.mesh_size=0.1", "time.t_end=0.1", "output.times=[0.05]",
        "output.xdmf=false", "output.figures=false", "time.error_estimate=true"]


def test_window_means_are_the_trapezoid_over_the_window():
    """A linear signal's mean over [T - w, T] is its value at T - w/2, wherever the steps
    fall in the window (they land on the output times); a window that reaches before
    t = 0 starts there."""
    means = WindowMeans([0.05, 0.1], window=0.04, dt=0.003)
    for t in sorted(set(np.arange(0.0, 0.1, 0.003).round(12)) | {0.05, 0.1}):
        if means.wants(t):
            means.add(t, [{"wall": "w", "x": 0.0, "y": 0.0, "s": 0.0, "p_n_facet": 1 + 10 * t,
                           "tau_facet": -t}])
    for T, expected in ((0.05, 0.03), (0.1, 0.08)):
        total = means.sums[T] / 0.04
        assert total[0, 0] == pytest.approx(1 + 10 * expected, rel=1e-12)
        assert total[0, 1] == pytest.approx(-expected, rel=1e-12)
    early = WindowMeans([0.02], window=0.04, dt=0.005)
    for t in (0.0, 0.005, 0.01, 0.015, 0.02):
        early.add(t, [{"wall": "w", "x": 0.0, "y": 0.0, "s": 0.0, "p_n_facet": t,
                       "tau_facet": 0.0}])
    assert early.sums[0.02][0, 0] / 0.02 == pytest.approx(0.01, rel=1e-12)


@pytest.fixture(scope="module")
def runs(shared_dir):
    return {dt: run_scene(load_scene("discharge", [*BASE, f"time.dt={dt}"]),
                          shared_dir / f"dt-{dt}", quiet=True)
            for dt in (0.005, 0.0025, 0.000625)}


@pytest.mark.parametrize("dt", [0.005, 0.0025])
def test_the_estimate_tracks_the_measured_error(runs, comm, dt):
    if comm.rank != 0:
        return  # the profiles and the estimate live on rank 0
    reference = runs[0.000625].window_means
    estimate = runs[dt].summary["time_error_estimate"]
    assert estimate["companion_dt"] == pytest.approx(2 * dt)
    for T in (0.05, 0.1):
        measured = [compare_profiles(runs[dt].window_means[T][w], reference[T][w])
                    for w in reference[T]]
        for measure in ("segment_normal", "profile"):
            ratio = estimate["at"][f"{T:g}"][measure] / max(m[measure] for m in measured)
            assert 1 / 3 <= ratio <= 3, (T, measure, ratio)


def test_the_estimate_falls_with_the_step(runs, comm):
    if comm.rank != 0:
        return
    coarse, fine = (runs[dt].summary["time_error_estimate"]["segment_normal"]
                    for dt in (0.005, 0.0025))
    assert fine < 0.7 * coarse  # order 1: about half

"""The work-precision study: its error measures and Richardson's extrapolation on data with
a known answer, and its quick grid on the discharge, whose errors must fall as h and dt fall
at the orders the full study found (docs/work-precision/report.md)."""
import math

import numpy as np
import pytest

from hopper_fenicsx.silo.wall_measures import GRID
from hopper_fenicsx.studies.precision_report import observed_order
from hopper_fenicsx import SceneError
from hopper_fenicsx.studies import work_precision as wp


def outcome_with(profile, discharged=1.0, times=(0.1,)):
    """An Outcome whose one wall carries the profile p(s) (tau = p / 2) at `times`."""
    s = np.linspace(0.0, 2.0, GRID)
    p = profile(s)
    walls = {"wall": (s, p, 0.5 * p)}
    run = wp.Run(mesh_size=0.1, degree=2, dt=0.01, rtol=1e-8, mode="newton")
    return wp.Outcome(run, ok=True, profiles={t: walls for t in times},
                      instant={t: walls for t in times}, discharged=discharged)


def test_richardson_recovers_the_order_and_the_limit():
    """p_h(s) = p(s) + C h^1.5 q(s): three levels give the order 1.5 and p itself."""
    exact = lambda s: 1e4 * (1 + s)  # noqa: E731
    levels = [(h, outcome_with(lambda s, h=h: exact(s) + 3e4 * h ** 1.5 * np.cos(s),
                               discharged=10 + 5 * h ** 1.5)) for h in (0.4, 0.2, 0.1)]
    order, limit = wp.extrapolated(levels)
    assert order == pytest.approx(1.5, abs=1e-9)
    s, p, tau = limit.profiles[0.1]["wall"]
    assert np.max(np.abs(p - exact(s))) < 1e-9 * np.max(exact(s))
    assert limit.discharged == pytest.approx(10.0, rel=1e-12)


def test_richardson_refuses_levels_that_do_not_converge():
    """Differences that do not shrink (order 0) or that grow give no extrapolation."""
    flat = [(h, outcome_with(lambda s, k=k: 1e4 + 100 * k * np.sin(s)))
            for k, h in enumerate((0.4, 0.2, 0.1))]
    assert wp.extrapolated(flat) is None


def test_error_measures_of_a_known_difference():
    """A reference p = 10 kPa and a run 1% higher over the first tenth of the wall: the
    first segment's force is 1% off (of the largest segment), the whole wall's 0.1%."""
    reference = outcome_with(lambda s: np.full_like(s, 1e4))
    run = outcome_with(lambda s: np.where(s <= 0.2, 1.01e4, 1e4))
    errors = wp.errors(run, reference)
    assert errors["segment_normal"] == pytest.approx(0.01, rel=2e-3)
    assert errors["resultant_normal_wall"] == pytest.approx(0.001, rel=2e-2)
    assert errors["segment_shear_wall"] == pytest.approx(0.01, rel=2e-3)
    # The first 5% of the wall is a corner, apart; the rest of the first segment is not.
    inner = np.sqrt((0.2 - 0.1) / 1.8) * 0.01
    assert errors["profile"] == pytest.approx(inner, rel=2e-2)


@pytest.mark.parametrize("at_start", [True, False])
def test_the_transition_band_is_reported_apart(at_start):
    """A 5% bump on the tenth of the wall next to the transition (at s = 0 or at the far
    end) is all in `transition`; a 1% bump in the middle is all in the away measures."""
    length = 2.0
    near = (lambda s: s <= 0.2) if at_start else (lambda s: s >= length - 0.2)
    reference = outcome_with(lambda s: np.full_like(s, 1e4))
    run = outcome_with(lambda s: 1e4 * (1 + 0.05 * near(s) + 0.01 * (abs(s - 1.0) <= 0.1)))
    run.ends = reference.ends = {"wall": at_start}
    errors = wp.errors(run, reference)
    assert errors["transition"] == pytest.approx(0.05, rel=2e-2)
    assert errors["segment_normal"] == pytest.approx(0.05, rel=2e-2)
    assert errors["segment_normal_away"] == pytest.approx(0.005, rel=2e-2)  # half a segment
    rms_middle = np.sqrt(0.2 / 1.3) * 0.01  # away: 0.6 to 1.9 m (or 0.1 to 1.4 m)
    assert errors["profile_away"] == pytest.approx(rms_middle, rel=3e-2)


def test_window_mean_removes_a_whole_period_of_ringing():
    """Samples over one period of p = A + B sin(2 pi t / T) average to A."""
    spec = wp.StudySpec(times=(0.1,), window=0.04, samples=4, t_end=0.1)
    rows = []
    for t in spec.sample_times():
        for i, s in enumerate(np.linspace(0, 1, 11)):
            value = 1e4 + 3e3 * math.sin(2 * math.pi * t / 0.04 + 0.3)
            rows.append({"time": t, "wall": "w", "x": 0.5, "s": s, "p_n_facet": value,
                         "tau_facet": 0.0})
    s, p, _ = wp.window_mean(rows, 0.1, spec)["w"]
    assert np.allclose(p, 1e4, rtol=1e-12)
    assert spec.sample_times() == pytest.approx([0.06, 0.07, 0.08, 0.09, 0.1])


def test_observed_order_is_the_log_log_slope():
    assert observed_order([0.4, 0.2, 0.1], [8e-2, 2e-2, 5e-3]) == pytest.approx(2.0)
    assert math.isnan(observed_order([0.4], [1e-2]))


@pytest.mark.parametrize("changes, field", [(dict(window=0.2), "study.window"),
                                            (dict(times=(0.2, 0.1)), "study.times"),
                                            (dict(dts=(0.01,)), "study.dts"),
                                            (dict(mesh_sizes=(0.05, 0.05)), "study.mesh_sizes")])
def test_bad_study_settings_name_their_field(changes, field):
    with pytest.raises(SceneError) as caught:
        wp.StudySpec(**changes)
    assert str(caught.value).startswith(field)


def test_unknown_study_key_is_refused(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text("[study]\nmesh_size = 0.05\nwindw = 0.04\n")
    with pytest.raises(SceneError) as caught:
        wp.StudySpec.from_toml(path)
    assert str(caught.value).startswith("study.windw")


def test_the_base_run_is_on_both_lines():
    """The scene's own mesh and dt join the h and dt lines even off the grid."""
    from hopper_fenicsx import load_scene
    base = load_scene("discharge")
    runs = wp.plan(wp.StudySpec(), base)
    lines = {f: sorted(getattr(r, k) for r in runs if f in r.families)
             for f, k in (("h", "mesh_size"), ("dt", "dt"), ("bdf2", "dt"))}
    assert lines["dt"] == [0.00125, 0.002, 0.0025, 0.005, 0.01]
    # BDF2 goes one halving further: it is the time reference of both dt lines.
    assert lines["bdf2"] == [0.000625, 0.00125, 0.002, 0.0025, 0.005, 0.01]
    assert lines["h"] == [0.0175, 0.025, 0.035, 0.05]
    reference = wp.reference_of("dt", runs)
    assert (reference.scheme, reference.dt) == ("bdf2", 0.000625)
    assert wp.reference_of("bdf2", runs) == reference
    base_run = next(r for r in runs if r.key == wp.base_key(wp.StudySpec(), base))
    assert set(base_run.families) == {"h", "dt", "rtol", "mode"}
    assert len({r.key for r in runs}) == len(runs)  # each run once


# Observed orders of the window-mean segment-force error against the time reference,
# which is the BDF2 family's finest step (backward Euler's own finest run would hide its
# error: it damps the gate's elastic ringing that the equations keep, docs/accuracy.md).
# Against it backward Euler's error falls at its order 1 (the quick grid, one core: 1.03;
# the full study: see docs/work-precision/report.md) and BDF2's faster (quick grid 1.57,
# below 2 because the ringing's phase is not resolved at these steps). In h the quick grid
# is on coarser meshes (0.1 to 0.05 against the full study's 0.05 to 0.0175) and finds
# 2.6: there the whole wall still converges, while on the full study's meshes what is left
# sits at the bin-hopper transition, whose peak moves between segments as the mesh is
# refined. So dt is asserted at backward Euler's order, BDF2 to beat it by 0.3, h only to
# fall at an order of at least 1.
ORDERS = {"dt": 1.0}
MINIMUM_QUICK_ORDER = {"h": 1.0, "bdf2": 1.3}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from mpi4py import MPI
    directory = tmp_path_factory.mktemp("work-precision")
    rows = wp.run_study(wp.StudySpec.quick(), directory, MPI.COMM_SELF, log=lambda *a, **k: None)
    return directory, rows


@pytest.mark.parametrize("family, knob", [("h", "mesh_size"), ("dt", "dt"), ("bdf2", "dt")])
def test_quick_grid_errors_fall_with_h_and_dt(quick, family, knob):
    _, rows = quick
    line = sorted((r for r in rows if r["family"] == family and not r["reference"]),
                  key=lambda r: -r[knob])
    errors = [r["segment_normal"] for r in line]
    assert all(r["completed"] for r in line)
    assert all(a > b for a, b in zip(errors, errors[1:])), errors  # falls as the step falls
    order = observed_order([r[knob] for r in line], errors)
    if family in MINIMUM_QUICK_ORDER:
        assert order >= MINIMUM_QUICK_ORDER[family], (order, errors)
    else:
        assert abs(order - ORDERS[family]) <= 0.3, (order, errors)


def test_quick_study_writes_its_outputs(quick):
    directory, rows = quick
    for name in ("study.csv", "work_precision.png", "convergence.png", "report.md"):
        assert (directory / name).stat().st_size > 0, name
    report = (directory / "report.md").read_text()
    assert "## The default's own error" in report and "## Observed orders" in report
    from hopper_fenicsx.outputs.io import read_csv
    table = read_csv(directory / "study.csv")
    assert len(table) == len(rows) and {"segment_normal", "profile", "wall_s"} <= set(table[0])


def test_quick_study_switch_pressure_holds_with_the_mesh(quick):
    """The design report's switch pressure (the corner's share of the wall left out) on the
    quick grid's meshes (0.1, 0.07, 0.05, P2, to 0.1 s): 49.6, 45.4 and 47.8 kPa, within 5%
    of the finest. The full study finds it within 6% (plane) and 3.5% (round) of the finest
    from 0.05 to 0.0175."""
    directory, rows = quick
    line = sorted((r for r in rows if r["family"] == "h"), key=lambda r: -r["mesh_size"])
    switch = [r["switch_pa"] for r in line]
    assert all(30e3 < p < 80e3 for p in switch), switch  # rho g H-scale: 1600*9.81*2.7 = 42 kPa
    assert all(abs(p / switch[-1] - 1) < 0.1 for p in switch), switch
    assert "## The switch pressure against the mesh" in (directory / "report.md").read_text()

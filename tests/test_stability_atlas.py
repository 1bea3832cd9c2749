"""Cases of the stability atlas (hopper_fenicsx/studies/stability.py), each with the
default settings in a process of its own: it completes, writes only finite numbers and
passes the atlas's physical checks (the bin wall under rho g z, the kinetic energy under
W H, no backflow through the outlet, the fill in equilibrium); some with their own
physics. Measured on one core: 2-20 s each."""
import pytest

from hopper_fenicsx.studies import stability

CASES = {c.name: c for c in stability.CASES}
FAST = ["fill E=5e5", "fill E=5e10", "fill nu=0.499", "fill nu=0.49 P1",
        "fill phi=0 (Tresca, c=1e4)", "fill phi=45", "fill psi=phi",
        "discharge c=1e5 (an arch)", "discharge viscosity=0", "discharge mu_w=0",
        "discharge outlet=0.05", "discharge mesh_size=0.1", "discharge P1",
        "discharge dt=0.05 (CFL 1)", "discharge mu_i"]


@pytest.fixture(scope="module")
def results(tmp_path_factory, comm):
    if comm.size > 1:
        pytest.skip("runs its own processes")
    directory = tmp_path_factory.mktemp("atlas")
    return {name: stability.run_case(CASES[name], directory) for name in FAST}


@pytest.mark.parametrize("name", FAST)
def test_atlas_case_completes_and_passes_its_checks(results, name):
    result = results[name]
    assert result.outcome == "completed", (result.outcome, result.message)
    assert stability.failed_checks(result) == [], result.checks
    assert result.checks["pressure_bound"] <= 1.0  # measured: 0.36-0.95
    if CASES[name].scene == "discharge":
        assert result.checks["kinetic"] < 1e-2  # measured: 4e-9 to 1e-3 of W H


def test_the_cohesive_arch_holds(results):
    """c = 1e5 Pa spans the 0.2 m outlet (a Mohr-Coulomb arch needs about rho g B / 2 =
    1.6e3 Pa): the gate opens and nothing flows out."""
    arch, free = results["discharge c=1e5 (an arch)"], results["discharge mesh_size=0.1"]
    assert abs(arch.checks["final_rate"]) < 1e-6  # on Beverloo's scale; measured 3e-9
    assert free.checks["final_rate"] > 1e-2  # the cohesionless fill flows (0.06)


def test_inviscid_flow_opens_fast_and_stays_below_beverloos_scale(results):
    """Viscosity 0 (rate-independent flow, kept solvable by the dynamic step viscosity,
    1e-2 E dt on the step's change of velocity, not on the flow): 0.1 s after the gate
    opens the rate is 0.68 of rho B sqrt(g B) (the atlas: 0.04-0.09 with the paper's
    1e3 Pa s, which damps the opening), and it stays below that scale."""
    inviscid = results["discharge viscosity=0"]
    assert 0.3 < inviscid.checks["final_rate"] < 1.0


def test_the_mu_i_law_opens_like_the_inviscid_flow(results):
    """mu(I) at material.viscosity = 0 (docs/mu-i.md; its floor rho d sqrt(g d), the
    dynamic step viscosity on the step's change of velocity): the gate opening is
    inertia's, 0.1 s after it the rate is that of viscosity 0 (the atlas: 0.68 of
    rho B sqrt(g B) both), far above the paper's 1e3 Pa s (0.04-0.09)."""
    mu_i, inviscid = results["discharge mu_i"], results["discharge viscosity=0"]
    assert 0.3 < mu_i.checks["final_rate"] < 1.0
    assert mu_i.checks["final_rate"] == pytest.approx(inviscid.checks["final_rate"], rel=0.1)


TWO_RANKS = ["fill E=5e5", "discharge mesh_size=0.1"]


@pytest.fixture(scope="module")
def on_two_ranks(tmp_path_factory, comm):
    if comm.size > 1:
        pytest.skip("runs its own processes")
    directory = tmp_path_factory.mktemp("atlas2")
    return {name: stability.run_case(CASES[name], directory, ranks=2) for name in TWO_RANKS}


@pytest.mark.parametrize("name", TWO_RANKS)
def test_atlas_case_on_two_ranks_matches_one(results, on_two_ranks, name):
    """The case under mpirun -n 2 (run.py -n 2): the same outcome and the same checks to
    solver tolerance (measured: equal to 1e-14, the fill's equilibrium error to 1e-7 of
    itself; since the default solves to solver.atol of the weight and keeps its matrix, 1e-8 of
    the kinetic energy)."""
    one, two = results[name], on_two_ranks[name]
    assert two.outcome == "completed", (two.outcome, two.message)
    assert two.steps == one.steps and two.retries == one.retries
    for key, value in one.checks.items():
        tolerance = 1e-3 * abs(value) if key == "equilibrium" else 1e-6 * max(abs(value), 1e-6)
        assert abs(two.checks[key] - value) <= tolerance, key


def test_an_atlas_case_kept_whole_leaves_nothing_out_and_checks_alike(tmp_path):
    """The atlas's --no-prune companion (for the time pruning saves): the fill at E = 5e5
    leaves out inertia, stress transport and the viscous term; kept whole, nothing is
    left out and the checks are the same."""
    case = CASES["fill E=5e5"]
    pruned = stability.run_case(case, tmp_path)
    kept = stability.run_case(case, tmp_path, prune=False)
    assert {"inertia", "stress_transport", "viscous"} <= set(pruned.left_out)
    assert kept.left_out == ()
    assert kept.checks["pressure_bound"] == pytest.approx(pruned.checks["pressure_bound"],
                                                          rel=1e-8)


ROUND = ["fill nu=0.499", "discharge c=1e5 (an arch)", "discharge mesh_size=0.1"]


@pytest.fixture(scope="module")
def round_silo(tmp_path_factory, comm):
    if comm.size > 1:
        pytest.skip("runs its own processes")
    directory = tmp_path_factory.mktemp("atlas-round")
    cases = stability.with_base([CASES[n] for n in ROUND],
                                ("geometry.model=axisymmetric", "geometry.mesh_size=0.05"))
    return directory, {c.name: stability.run_case(c, directory) for c in cases}


@pytest.mark.parametrize("name", ROUND)
def test_the_round_silos_atlas_case_passes_its_checks(round_silo, name):
    """`run.py study stability --set geometry.model=axisymmetric`: the base changes under
    each case, whose own variation still wins (the mesh_size=0.1 case runs at 0.1 over a
    base of 0.05)."""
    import tomllib
    directory, results = round_silo
    result = results[name]
    assert result.outcome == "completed", (result.outcome, result.message)
    assert stability.failed_checks(result) == [], result.checks
    folder = result.case.folder(directory)
    geometry = tomllib.loads((folder / "scene.toml").read_text())["geometry"]
    assert geometry["model"] == "axisymmetric"
    assert geometry["mesh_size"] == (0.1 if "mesh_size" in name else 0.05)


def test_the_round_arch_holds_and_the_cohesionless_round_fill_flows(round_silo):
    """On Beverloo's round scale rho D^2 sqrt(g D) (the whole silo's kg/s): c = 1e5 Pa
    holds the arch over the 0.2 m outlet (measured -6e-11), the cohesionless fill flows
    (0.012 at t = 0.1 s)."""
    _, results = round_silo
    assert abs(results["discharge c=1e5 (an arch)"].checks["final_rate"]) < 1e-6
    assert 3e-3 < results["discharge mesh_size=0.1"].checks["final_rate"] < 0.1


def test_a_bad_base_is_one_line_and_exit_2_before_any_case(tmp_path, capsys, comm):
    if comm.size > 1:
        pytest.skip("a command line of rank 0")
    out = tmp_path / "atlas"
    assert stability.main(["-o", str(out), "--set", "geometry.model=round"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: geometry.model:"), err
    assert not out.exists()

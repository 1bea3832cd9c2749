"""Pruning is exact and saves work (pruning.py): for each kind of piece a scene can leave
out, the scene with that coefficient made tiny, and the same scene with everything kept
(prune=False), give the pruned run's wall pressures to 1e-8 of their largest value, while
the pruned run assembles fewer terms and smaller integrands and stores fewer values
(model.footprint, counted over all ranks)."""
import numpy as np
import pytest

from hopper_fenicsx import load_scene, run_scene
from hopper_fenicsx.model.footprint import footprint

pytestmark = pytest.mark.parallel

# The runs are compared to 1e-8 of the largest wall pressure: solved to 1e-9 of the weight
# (the default's 1e-6 leaves differences of 4e-8 between two paths to one answer).
COARSE = ("geometry.mesh_size=0.1", "output.xdmf=false", "output.figures=false",
          "solver.atol=1e-9")
# A discharge's gate opening, short: ten steps after its own fill.
OPENING = ("time.t_end=0.02", "output.times=[0.01]")


def run(name, overrides, directory, comm, prune=True):
    scene = load_scene(name, [*COARSE, *(OPENING if name == "discharge" else ()), *overrides])
    return run_scene(scene, directory, comm, quiet=True, prune=prune)


def pressures(result, comm) -> np.ndarray:
    """Every wall station's p_n at every output time, in a fixed order (on every rank)."""
    rows = comm.bcast(result.wall_rows if comm.rank == 0 else None, root=0)
    table = sorted((r["time"], r["wall"], round(r["x"], 9), round(r["y"], 9), r["p_n"])
                   for r in rows)
    return np.array([row[-1] for row in table])


def agree(a, b, comm) -> float:
    pa, pb = pressures(a, comm), pressures(b, comm)
    assert pa.shape == pb.shape and pa.size > 0
    return float(np.max(np.abs(pa - pb)) / np.max(np.abs(pa)))


# kind: (scene, pruned overrides, tiny overrides, piece left out)
KINDS = {
    # An elastic fill against Mohr-Coulomb that never yields (c = 1e12 Pa, associated so
    # that no step viscosity enters): no return map, no plastic fields.
    "elastic": ("fill", ["material.model=elastic"],
                ["material.model=mohr_coulomb", "material.c=1e12", "material.psi=30"],
                "plasticity"),
    # Friction walls at mu_w = 0 are slip walls: no friction term, no friction history.
    "frictionless walls": ("fill", ["boundaries.bin_wall.mu_w=0",
                                    "boundaries.hopper_wall.mu_w=0"],
                           ["boundaries.bin_wall.mu_w=1e-12",
                            "boundaries.hopper_wall.mu_w=1e-12"], "friction:bin_wall"),
    # An inviscid opening: no viscous term (the dynamic step viscosity tops it up alike).
    "inviscid": ("discharge", ["material.viscosity=0"], ["material.viscosity=1e-12"],
                 "viscous"),
    # A traction-free top: no traction term.
    "traction-free top": ("fill", [], ["boundaries.top.pressure=1e-12"], "traction:top"),
}


@pytest.fixture(scope="module")
def runs(shared_dir, comm):
    out = {}
    for kind, (name, pruned, tiny, _) in KINDS.items():
        tag = kind.replace(" ", "_")
        out[kind] = (run(name, pruned, shared_dir / f"{tag}-pruned", comm),
                     run(name, [*pruned, *tiny], shared_dir / f"{tag}-tiny", comm),
                     run(name, pruned, shared_dir / f"{tag}-kept", comm, prune=False))
    return out


@pytest.mark.parametrize("kind", list(KINDS))
def test_pruned_run_equals_the_tiny_coefficient_and_the_kept_run(runs, comm, kind):
    pruned, tiny, kept = runs[kind]
    piece = KINDS[kind][3]
    assert piece in pruned.summary["left_out"] and piece not in tiny.summary["left_out"]
    assert piece in kept.summary["kept_at_zero"]
    assert agree(pruned, tiny, comm) < 1e-8
    assert agree(pruned, kept, comm) < 1e-8


@pytest.mark.parametrize("kind", list(KINDS))
def test_pruned_run_assembles_and_stores_less(runs, kind):
    """Measured at mesh_size 0.1 (pruned / tiny / kept): elastic 41230 / 81526 / 89256
    stored values and no return map; frictionless walls 5 / 7 / 11 terms, 61 / 209 / 278
    residual UFL nodes, 74104 / 84000 / 89256 values; inviscid 9 / 10 / 12 terms, 239 /
    266 / 286 nodes; traction-free top 7 / 8 / 11 terms, 209 / 223 / 278 nodes."""
    pruned, tiny, kept = (footprint(r.problem) for r in runs[kind])
    for other in (tiny, kept):
        assert pruned["terms"] <= other["terms"]
        assert pruned["stored_values"] <= other["stored_values"]
        if kind == "elastic":  # the stress is UFL in v instead of the return map's data
            assert not pruned["return_map"] and other["return_map"]
            assert pruned["stored_values"] < 0.6 * other["stored_values"]
        else:
            assert pruned["terms"] < other["terms"]
            assert pruned["residual_nodes"] < other["residual_nodes"]
        if kind == "frictionless walls":  # no friction history, no tie branches
            assert pruned["stored_values"] < other["stored_values"]


def test_a_quasi_static_scene_compiles_no_inertia_and_does_no_transport(runs, comm):
    """The fill against itself with everything kept: the inertia and convection terms at a
    zero weight, the stress transport done and weighed by zero."""
    pruned, _, kept = runs["traction-free top"]
    assert {"inertia", "stress_transport"} <= set(pruned.summary["left_out"])
    a, b = footprint(pruned.problem), footprint(kept.problem)
    assert not a["stress_transport"] and b["stress_transport"]
    assert "inertia" not in pruned.problem.terms and "inertia" in kept.problem.terms
    assert a["stored_values"] < b["stored_values"]
    assert agree(pruned, kept, comm) < 1e-8


def test_a_checkpoint_resumes_only_with_its_own_pruning(runs, shared_dir, comm):
    """A kept run's checkpoint holds fields a pruned run has not (and the other way round):
    resuming it the other way is refused, naming the switch, before anything is written."""
    from hopper_fenicsx.errors import SceneError
    kept = runs["traction-free top"][2]
    scene = load_scene("fill", [*COARSE, "time.t_end=1.2"])
    before = sorted(p.name for p in kept.directory.iterdir()) if comm.rank == 0 else None
    with pytest.raises(SceneError) as err:
        run_scene(scene, kept.directory, comm, quiet=True, resume=True, prune=True)
    assert err.value.field == "--no-prune"
    if comm.rank == 0:
        assert sorted(p.name for p in kept.directory.iterdir()) == before

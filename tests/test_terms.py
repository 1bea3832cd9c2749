"""A scene assembles only the terms it uses: an unneeded term is absent, not zero."""
import pytest

from hopper_fenicsx import load_scene
from hopper_fenicsx.model.problem import Problem
from hopper_fenicsx.scene.boundary_kinds import Slip

pytestmark = pytest.mark.parallel


def terms_of(overrides, **boundaries):
    scene = load_scene("fill", overrides)
    scene = scene.replace(boundaries={**scene.boundaries, **boundaries})
    return set(Problem(scene).term_names())


def test_fill_terms():
    assert terms_of([]) == {"stress", "step_viscosity", "gravity", "wall_normal:bin_wall",
                            "wall_friction:bin_wall", "wall_normal:hopper_wall",
                            "wall_friction:hopper_wall"}


@pytest.mark.parametrize("overrides", [["solver.step_viscosity=0"], ["material.model=elastic"],
                                       ["material.psi=30"]])
def test_step_viscosity_only_where_a_quasi_static_yield_needs_it(overrides):
    """An elastic or an associated scene is well posed without it, and 0 switches it off."""
    assert "step_viscosity" not in terms_of(overrides)


@pytest.mark.parametrize("overrides, present", [
    ([], False),  # the paper's dt = 0.002: mu = 1e-2 E dt already
    (["time.dt=0.0019"], False),
    (["time.dt=0.005"], True),
    (["time.dt=0.005", "material.viscosity=2500"], False),
    (["time.dt=0.005", "solver.dynamic_step_viscosity=0"], False),
    (["time.dt=0.005", "material.psi=30"], False),
])
def test_dynamic_step_viscosity_only_tops_up_a_small_viscosity(overrides, present):
    """A dynamic step gets the dashpot only where the material's viscosity is below
    dynamic_step_viscosity * E * dt; the default discharge is the paper's equations."""
    scene = load_scene("discharge", ["initial.from_scene=", *overrides])
    assert ("step_viscosity" in Problem(scene).term_names()) == present


def test_frictionless_walls_and_no_gravity_leave_their_terms_out():
    names = terms_of(["boundaries.hopper_wall.mu_w=0", "loading.gravity=0"], bin_wall=Slip())
    assert names == {"stress", "step_viscosity", "wall_normal:bin_wall", "wall_normal:hopper_wall"}


def test_surcharge_adds_a_traction_term():
    assert "traction:top" in terms_of(["boundaries.top.pressure=1000.0"])

"""The rate-law extension point: a second rate-dependent law, a shear-thinning power-law
fluid K gamma_dot^n, written here as one class and registered with one line, runs through
the scene language, pruning, the forms, the solver and the outputs like the paper's
Newtonian law.

The case with a known answer is a Bingham-type shear layer: a Tresca layer (phi = psi = 0,
cohesion c) sheared at a uniform rate gamma_dot (the velocity U y / H prescribed around it).
Once the elastic shear has reached the yield stress the wall carries tau = c + tau_v, with
tau_v = K gamma_dot^n for the power law and mu gamma_dot for the Newtonian law; the lid's
reaction gives it back within 1e-4 of tau_v (the velocity is linear: exact in P2).
"""
import math

import pytest
from mpi4py import MPI

from hopper_fenicsx import run_scene, scene_from_dict
from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.materials import interface
from hopper_fenicsx.outputs.io import read_csv

pytestmark = pytest.mark.parallel

C, H, L = 100.0, 0.5, 1.0  # yield stress (Pa), layer height and length (m)


class PowerLaw:
    """sigma_v = 2 eta dev(d), eta = K (gamma_eq^2 + floor^2)^((n - 1) / 2), gamma_eq =
    sqrt(2 dev d : dev d) (gamma_dot in simple shear): tau = K gamma_dot^n."""

    what = "the power-law viscous term 2 eta(d) dev d(v) : grad w"
    NAMES = ("K", "n", "rate_floor")

    @staticmethod
    def check(spec) -> None:
        given = spec.viscous_arguments
        for name in given:
            if name not in PowerLaw.NAMES:
                raise SceneError(f"material.viscous_parameters.{name}", "unknown parameter")
        if not given.get("K", 0) > 0:
            raise SceneError("material.viscous_parameters.K", "must be > 0")
        if not 0 < given.get("n", 1.0) <= 2:
            raise SceneError("material.viscous_parameters.n", "must lie in (0, 2]")

    def __init__(self, spec, unit: bool = False):
        given = spec.viscous_arguments
        self.K, self.n = (1.0 if unit else given["K"]), given.get("n", 1.0)
        self.rate_floor = given.get("rate_floor", 1e-6)
        self.floor_viscosity = 0.0 if self.n < 1 else self.K * self.rate_floor ** (self.n - 1)
        self.active = True
        self.reason = f"material.viscous = power_law, K = {self.K:g}"

    def stress(self, ctx, v):
        import ufl
        d = ctx.strain_vector(v)
        mean = (d[0] + d[1] + d[2]) / 3
        dev = [d[i] - mean for i in range(3)] + [d[3]]
        rate2 = 2 * (dev[0] ** 2 + dev[1] ** 2 + dev[2] ** 2 + 2 * dev[3] ** 2)
        eta = self.K * (rate2 + self.rate_floor ** 2) ** ((self.n - 1) / 2)
        return ufl.as_vector([2 * eta * component for component in dev])


def shear_layer(rate: float, viscous: dict) -> dict:
    lid = f"{rate} * y"
    return {
        "name": "shear_layer",
        "mesh": {"polygon": [[0, 0], [L, 0], [L, H], [0, H]],
                 "edges": ["bottom", "right", "top", "left"], "size": 0.125},
        "material": {"model": "mohr_coulomb", "E": 1e7, "nu": 0.3, "phi": 0.0, "psi": 0.0,
                     "c": C, **viscous},
        "loading": {"gravity": 0.0, "quasi_static": True},
        "time": {"dt": 0.01, "t_end": 0.05},
        "output": {"xdmf": False, "figures": False, "times": [0.05]},
        "boundaries": {name: {"kind": "velocity", "value": [lid, 0.0]}
                       for name in ("bottom", "right", "top", "left")},
    }


@pytest.fixture
def power_law(monkeypatch):
    monkeypatch.setitem(interface.RATE_LAWS, "power_law", PowerLaw)  # the one registry line


def lid_shear(tmp_path, name, data) -> float:
    comm = MPI.COMM_WORLD
    folder = comm.bcast(str(tmp_path / name) if comm.rank == 0 else None)
    result = run_scene(scene_from_dict(data), folder, comm, quiet=True)
    assert "viscous" in result.summary["terms"]
    rows = read_csv(result.directory / "reactions.csv") if comm.rank == 0 else None
    rows = comm.bcast(rows)
    top = [r for r in rows if r["boundary"] == "top" and math.isclose(float(r["time"]), 0.05)]
    return float(top[0]["Fx"]) / L


@pytest.mark.parametrize("rate", [0.2, 1.0, 5.0])
def test_power_law_shear_layer(tmp_path, power_law, rate):
    K, n = 60.0, 0.5
    params = {"viscous": "power_law", "viscous_parameters": {"K": K, "n": n}}
    tau = lid_shear(tmp_path, f"power-{rate}", shear_layer(rate, params))
    expected = K * rate ** n
    assert tau - C == pytest.approx(expected, rel=1e-4)


def test_newtonian_shear_layer_is_the_power_law_at_n_1(tmp_path, power_law):
    rate, mu = 2.0, 40.0
    newtonian = lid_shear(tmp_path, "newtonian", shear_layer(rate, {"viscosity": mu}))
    power = lid_shear(tmp_path, "power", shear_layer(
        rate, {"viscous": "power_law", "viscous_parameters": {"K": mu, "n": 1.0}}))
    assert newtonian - C == pytest.approx(mu * rate, rel=1e-4)
    assert power == pytest.approx(newtonian, rel=1e-6)


def test_the_law_checks_its_own_parameters(power_law):
    data = shear_layer(1.0, {"viscous": "power_law", "viscous_parameters": {"K": -1.0}})
    with pytest.raises(SceneError, match="material.viscous_parameters.K"):
        scene_from_dict(data)
    data = shear_layer(1.0, {"viscous": "bingham"})
    with pytest.raises(SceneError, match="material.viscous"):
        scene_from_dict(data)

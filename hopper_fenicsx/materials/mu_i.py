"""The mu(I) rate law (`material.viscous = "mu_i"`): the rate-dependent excess of the
granular mu(I) rheology over the Mohr-Coulomb part's static friction.

In steady simple shear the total shear resistance is mu(I) p with (Jop, Forterre and
Pouliquen, Nature 441 (2006) 727)

    mu(I) = mu_s + (mu_2 - mu_s) / (I_0 / I + 1),   I = gamma_dot d / sqrt(p / rho_s).

The Mohr-Coulomb part carries mu_s p (c = 0, psi = 0: mu_s = sin(phi), docs/mu-i.md), so
this law adds only the excess, a viscous stress 2 eta dev d with

    eta = (mu(I) - mu_s) p / gamma_eq = (mu_2 - mu_s) p d / (I_0 sqrt(p / rho_s) + gamma_eq d),

gamma_eq = sqrt(2 dev d : dev d) (gamma_dot in simple shear). The second form is the first
multiplied through by I / I (no 0 / 0 as gamma_eq -> 0; it tends to the bounded
(mu_2 - mu_s) d sqrt(rho_s p) / I_0 there).

Regularisation (docs/mu-i.md): eta is never below a floor viscosity, material.viscosity if
it is > 0, else rho d sqrt(g d) (g = 9.81 m/s2): the viscosity scale of a layer one grain
deep, which keeps a stress-free (p = 0) or tensile region viscous instead of inviscid; the
rate under the square root carries RATE_FLOOR^2, so the law and its derivative are finite
at rest. p is the Mohr-Coulomb pressure -(s_1 + s_3) / 2 (major and minor principal
stresses, the hoop one included in an axisymmetric section) of the committed stress, clipped
at 0 in tension: lagged one step, so the stress is a function of v only and its UFL
derivative is the consistent Newton tangent for that p.

Defaults (glass beads, Jop et al. 2006): mu_2 = mu_s + 0.26 (their tan 32.76 deg - tan 20.9
deg = 0.64 - 0.38), I_0 = 0.279, grain_size d = 0.53 mm, grain_density rho_s = 2450 kg/m3.
`mu_s` may be given: it is then checked against sin(phi) (the law always uses sin(phi)).
"""
from __future__ import annotations

import math

import numpy as np

from hopper_fenicsx.errors import SceneError

GRAVITY = 9.81  # m/s2: the floor's scale rho d sqrt(g d)
RATE_FLOOR = 1e-9  # 1/s: gamma_eq = sqrt(2 dev d : dev d + RATE_FLOOR^2)
MU_S_TOLERANCE = 0.005  # a given mu_s must match sin(phi) to this (two published digits)
JOP_2006 = {"mu_excess": 0.64 - 0.38, "I_0": 0.279, "grain_size": 0.53e-3,
            "grain_density": 2450.0}
NAMES = ("mu_s", "mu_2", "I_0", "grain_size", "grain_density", "solid_fraction")


def static_friction(phi_degrees: float) -> float:
    """mu_s of the Mohr-Coulomb part in steady simple shear (c = 0, psi = 0): sin(phi)."""
    return math.sin(math.radians(phi_degrees))


def mu_of_I(I, mu_s, mu_2, I_0):
    """mu(I) = mu_s + (mu_2 - mu_s) / (I_0 / I + 1), written I / (I_0 + I) (I = 0 allowed)."""
    I = np.asarray(I, dtype=float)
    return mu_s + (mu_2 - mu_s) * I / (I_0 + I)


def inertial_number(rate, p, d, rho_s):
    """I = gamma_dot d / sqrt(p / rho_s)."""
    return np.asarray(rate, dtype=float) * d / np.sqrt(np.asarray(p, dtype=float) / rho_s)


def excess_viscosity(rate, p, mu_s, mu_2, I_0, d, rho_s, floor=0.0):
    """NumPy twin of the law's eta: max((mu_2 - mu_s) p d / (I_0 sqrt(p / rho_s) + rate d),
    floor), p clipped at 0, `rate` the regularised gamma_eq."""
    p = np.maximum(np.asarray(p, dtype=float), 0.0)
    rate = np.asarray(rate, dtype=float)
    eta = (mu_2 - mu_s) * p * d / (I_0 * np.sqrt(p / rho_s) + rate * d)
    return np.maximum(eta, floor)


def pressure(stress) -> np.ndarray:
    """NumPy twin of the law's p: -(s_1 + s_3) / 2 of (N, 4) states, clipped at 0."""
    s = np.asarray(stress, dtype=float)
    mean = 0.5 * (s[:, 0] + s[:, 1])
    radius = np.sqrt((0.5 * (s[:, 0] - s[:, 1])) ** 2 + s[:, 3] ** 2)
    major = np.maximum(mean + radius, s[:, 2])
    minor = np.minimum(mean - radius, s[:, 2])
    return np.maximum(-0.5 * (major + minor), 0.0)


def equivalent_rate(d) -> np.ndarray:
    """NumPy twin of gamma_eq (regularised) of (N, 4) rates [xx, yy, zz, xy] (tensor xy)."""
    d = np.asarray(d, dtype=float)
    mean = d[:, :3].sum(axis=1) / 3
    dev2 = ((d[:, :3] - mean[:, None]) ** 2).sum(axis=1) + 2 * d[:, 3] ** 2
    return np.sqrt(2 * dev2 + RATE_FLOOR ** 2)


def viscous_stress(d, stress, law) -> np.ndarray:
    """NumPy twin of MuI.stress: (N, 4) 2 eta dev d of rates `d` and committed `stress`."""
    d = np.asarray(d, dtype=float)
    eta = excess_viscosity(equivalent_rate(d), pressure(stress), law.mu_s, law.mu_2, law.I_0,
                           law.grain_size, law.grain_density, law.floor_viscosity)
    mean = d[:, :3].sum(axis=1) / 3
    dev = d.copy()
    dev[:, :3] -= mean[:, None]
    return 2 * eta[:, None] * dev


def _parameters(spec) -> dict:
    """The law's parameters with their defaults, unchecked."""
    given = spec.viscous_arguments
    mu_s = static_friction(spec.phi)
    values = {"mu_s": mu_s, "mu_2": given.get("mu_2", mu_s + JOP_2006["mu_excess"]),
              "I_0": given.get("I_0", JOP_2006["I_0"]),
              "grain_size": given.get("grain_size", JOP_2006["grain_size"])}
    if "solid_fraction" in given:
        values["grain_density"] = spec.rho / given["solid_fraction"]
    else:
        values["grain_density"] = given.get("grain_density", JOP_2006["grain_density"])
    return values


def floor_viscosity(spec, grain_size: float) -> float:
    """The least viscosity: material.viscosity if > 0, else rho d sqrt(g d) (Pa s)."""
    if spec.viscosity > 0:
        return spec.viscosity
    return spec.rho * grain_size * math.sqrt(GRAVITY * grain_size)


class MuI:
    """The mu(I) excess over Mohr-Coulomb: 2 eta dev d, eta = (mu(I) - mu_s) p / gamma_eq."""

    what = ("the mu(I) viscous term 2 eta(p, d) dev d(v) : grad w, eta = (mu(I) - mu_s) p / "
            "gamma_eq at the committed pressure; the viscous stress in fields.xdmf")

    @staticmethod
    def check(spec) -> None:
        given = spec.viscous_arguments
        where = "material.viscous_parameters"
        for name, value in given.items():
            if name not in NAMES:
                raise SceneError(f"{where}.{name}", f"unknown parameter of the mu_i law (it "
                                 f"takes {', '.join(NAMES)})")
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise SceneError(f"{where}.{name}", f"must be a finite number, got {value!r}")
        if not spec.viscosity >= 0:
            raise SceneError("material.viscosity", f"must be >= 0 (the mu_i law's floor), "
                             f"got {spec.viscosity}")
        if "grain_density" in given and "solid_fraction" in given:
            raise SceneError(f"{where}.solid_fraction", "give grain_density or solid_fraction "
                             "(grain_density = rho / solid_fraction), not both")
        if "solid_fraction" in given and not 0 < given["solid_fraction"] <= 1:
            raise SceneError(f"{where}.solid_fraction", f"must lie in (0, 1], got "
                             f"{given['solid_fraction']}")
        values = _parameters(spec)
        if not 1e-7 <= values["grain_size"] <= 1.0:
            raise SceneError(f"{where}.grain_size", f"must lie in [1e-7, 1] m, got "
                             f"{values['grain_size']}")
        if not spec.rho <= values["grain_density"] <= 1e5:
            raise SceneError(f"{where}.grain_density", f"must lie in [material.rho = "
                             f"{spec.rho:g}, 1e5] kg/m3 (a solid fraction <= 1), got "
                             f"{values['grain_density']:g}")
        if not 1e-6 <= values["I_0"] <= 1e3:
            raise SceneError(f"{where}.I_0", f"must lie in [1e-6, 1e3], got {values['I_0']}")
        mu_s = values["mu_s"]
        if "mu_s" in given and not abs(given["mu_s"] - mu_s) <= MU_S_TOLERANCE:
            raise SceneError(f"{where}.mu_s", f"{given['mu_s']:g} is not the Mohr-Coulomb "
                             f"part's static friction sin(phi) = {mu_s:.4f} (phi = "
                             f"{spec.phi:g} deg): set phi = asin(mu_s) = "
                             f"{math.degrees(math.asin(min(max(given['mu_s'], 0), 1))):.3f} "
                             f"deg, or leave mu_s out (docs/mu-i.md)")
        if not mu_s < values["mu_2"] <= 10:
            raise SceneError(f"{where}.mu_2", f"must lie in (mu_s = sin(phi) = {mu_s:.4f}, "
                             f"10], got {values['mu_2']:g}")

    def __init__(self, spec, unit: bool = False):
        """`unit` is accepted for the interface; the law is always active (mu_2 > mu_s)."""
        values = _parameters(spec)
        self.mu_s, self.mu_2, self.I_0 = values["mu_s"], values["mu_2"], values["I_0"]
        self.grain_size, self.grain_density = values["grain_size"], values["grain_density"]
        # the least viscosity the law gives anywhere
        self.floor_viscosity = floor_viscosity(spec, self.grain_size)
        self.active = True
        floor = ("material.viscosity" if spec.viscosity > 0 else "rho d sqrt(g d)")
        self.reason = (f"material.viscous = mu_i: mu_s = sin(phi) = {self.mu_s:.4g}, mu_2 = "
                       f"{self.mu_2:.4g}, I_0 = {self.I_0:g}, d = {self.grain_size:g} m, "
                       f"rho_s = {self.grain_density:g} kg/m3, floor {floor} = "
                       f"{self.floor_viscosity:.4g} Pa s")

    def pressure(self, stress):
        """p = -(s_1 + s_3) / 2 of a stress 4-vector (UFL), clipped at 0 in tension.

        Not the 3-D mean -tr(s) / 3: the Mohr-Coulomb part's largest shear stress is
        sin(phi) times this p, so the two parts add up to mu(I) p with one p whatever the
        intermediate (out-of-plane or hoop) stress is; in plane strain that stress stays
        where elasticity put it (2 nu s_xx after an in-plane confinement), and the 3-D mean
        put the shear cell's tau / p 3.5% below mu(I) at I = 1 (docs/mu-i.md)."""
        import ufl
        mean = (stress[0] + stress[1]) / 2
        radius = ufl.sqrt(((stress[0] - stress[1]) / 2) ** 2 + stress[3] ** 2)
        major = ufl.max_value(mean + radius, stress[2])
        minor = ufl.min_value(mean - radius, stress[2])
        return ufl.max_value(-(major + minor) / 2, 0.0)

    def viscosity(self, p, rate):
        """eta of a pressure and a (regularised) gamma_eq, UFL."""
        import ufl
        d, rho_s = self.grain_size, self.grain_density
        eta = (self.mu_2 - self.mu_s) * p * d / (self.I_0 * ufl.sqrt(p / rho_s) + rate * d)
        return ufl.max_value(eta, self.floor_viscosity)

    def stress(self, ctx, v):
        """2 eta dev d(v) as a UFL 4-vector [xx, yy, zz, xy], p of the committed stress."""
        import ufl
        d = ctx.strain_vector(v)
        mean = (d[0] + d[1] + d[2]) / 3
        dev = [d[i] - mean for i in range(3)] + [d[3]]
        rate = ufl.sqrt(2 * (dev[0] ** 2 + dev[1] ** 2 + dev[2] ** 2 + 2 * dev[3] ** 2)
                        + RATE_FLOOR ** 2)
        # p of the last committed stress (BDF2 too): explicit in p, implicit in v, so the
        # UFL derivative of this stress in v is its consistent tangent
        eta = self.viscosity(self.pressure(ctx.stress_n), rate)
        return ufl.as_vector([2 * eta * component for component in dev])

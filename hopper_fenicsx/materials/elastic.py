"""Linear isotropic elasticity: the one home of the Lame parameters and of E and nu's
admissible ranges, the point stiffness, and the elastic material of the forms (rate form:
s^{n+1} = s* + D : (dt d(v))). The point maths import without UFL or dolfinx (the scene's
validation and the return map use them)."""
from __future__ import annotations

import math

import numpy as np

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.materials.history import StressHistory


def lame_parameters(E: float, nu: float) -> tuple[float, float]:
    """(lambda, G) of Young's modulus E and Poisson's ratio nu."""
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


def material_number(name: str, value) -> float:
    """`material.<name>` as a finite float, or the SceneError naming it."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise SceneError(f"material.{name}", f"must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise SceneError(f"material.{name}", f"must be finite, got {value!r}")
    return value


def check_elastic(E, nu) -> tuple[float, float]:
    """E and nu as floats, or the SceneError naming the one out of range."""
    E, nu = material_number("E", E), material_number("nu", nu)
    if not E > 0:
        raise SceneError("material.E", f"Young's modulus must be > 0 Pa, got {E}")
    if not -1.0 < nu < 0.5:
        raise SceneError("material.nu", f"Poisson's ratio must be in (-1, 0.5), got {nu}")
    return E, nu


def _check_components(components) -> int:
    if components not in (4, 6):
        raise ValueError(f"components must be 4 [xx, yy, zz, xy] or 6 [xx, yy, zz, xy, yz, xz], "
                         f"got {components!r}")
    return components


def elastic_stiffness(E: float, nu: float, components: int = 4) -> np.ndarray:
    """(n, n) isotropic stiffness D with ``stress = strain @ D.T``, n = `components`.

    Acts on ``[exx, eyy, ezz, exy]`` (4, plane and axisymmetric) or
    ``[exx, eyy, ezz, exy, eyz, exz]`` (6, three-dimensional), tensor shear, hence
    ``D[k, k] = 2G`` on the shears.
    """
    n = _check_components(components)
    lam, G = lame_parameters(E, nu)
    D = np.zeros((n, n))
    D[:3, :3] = lam
    D[range(n), range(n)] += 2.0 * G
    return D


def elastic_compliance(E: float, nu: float, components: int = 4) -> np.ndarray:
    """(n, n) inverse of :func:`elastic_stiffness`: ``strain = stress @ C.T``."""
    n = _check_components(components)
    C = np.full((n, n), 0.0)
    C[:3, :3] = -nu / E
    C[[0, 1, 2], [0, 1, 2]] = 1.0 / E
    C[range(3, n), range(3, n)] = (1.0 + nu) / E  # 1 / (2G), tensor shear
    return C


def hooke_increment(strain, lmbda, shear_modulus):
    """Isotropic Hooke's law on a strain increment state vector (UFL): a 4-vector
    [xx, yy, zz, xy] or a 3-D six-vector [xx, yy, zz, xy, yz, xz], tensor shear."""
    import ufl  # the forms' side only: the point maths above import without UFL
    volumetric = strain[0] + strain[1] + strain[2]
    return ufl.as_vector([lmbda * volumetric + 2 * shear_modulus * strain[i] for i in range(3)]
                         + [2 * shear_modulus * strain[i] for i in range(3, strain.ufl_shape[0])])


class ElasticMaterial(StressHistory):
    """Linear isotropic elasticity in rate form: the trial stress is UFL in v."""

    needs_return_map = False

    @staticmethod
    def check(spec) -> None:
        check_elastic(spec.E, spec.nu)

    @staticmethod
    def pruning(spec) -> tuple[bool, str]:
        return False, "material.model = elastic: no yield surface"

    def __init__(self, spec, ctx, convection=None, transport_weight=1.0, **_):
        super().__init__(ctx, convection, transport_weight)
        self.spec = spec
        self.lmbda, self.shear_modulus = lame_parameters(spec.E, spec.nu)
        self._commit_expression = ctx.point_expression(self.stress(ctx))

    def stress(self, ctx):
        """The step's trial stress as a UFL state vector of the unknown velocity."""
        increment = hooke_increment(ctx.dt * ctx.strain_vector(ctx.v),
                                    self.lmbda, self.shear_modulus)
        return self.start + increment

    def stress_jacobian(self, ctx, trial, preconditioner: bool = False):
        return None  # the stress is UFL in v: its derivative comes with the residual's

    def update(self):
        pass

    def update_tangent(self):
        pass

    def commit(self):
        self.ctx.interpolate_points(self.ctx.stress_n, self._commit_expression)

    def output_fields(self) -> dict:
        return {}

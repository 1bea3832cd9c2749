"""The paper's rate-dependent part: a Newtonian viscous stress 2 mu dev(d), mu =
`material.viscosity` (Pa s), added to the rate-independent material's stress.

dev takes a third of the 3-D trace, with d_zz = 0 in plane strain and the hoop rate v_r / r
in an axisymmetric section; on a 3-D mesh the state is the six-vector [xx, yy, zz, xy, yz,
xz]. `viscous_stress` is the same law on point arrays (tests)."""
from __future__ import annotations

import numpy as np

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.materials.kinematics import as_gradients


def viscous_stress(grad_v, mu) -> np.ndarray:
    """``2 mu dev(d)``, d = sym(grad v): (N, 4) of (N, 2, 2) gradients with d_zz = 0, or
    (N, 6) [xx, yy, zz, xy, yz, xz] of (N, 3, 3) ones.

    The deviator uses the 3-D trace, so in 2-D ``sigma_zz = -2 mu tr(d) / 3``.
    ``mu`` is a scalar or an (N,) array (Pa s).
    """
    if np.ndim(grad_v) == 3 and np.shape(grad_v)[1:] == (3, 3):
        L = np.asarray(grad_v, dtype=float)
        d = 0.5 * (L + L.transpose(0, 2, 1))
        dev = d - np.trace(d, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3.0
        mu2 = 2.0 * np.asarray(mu, dtype=float).reshape(-1, 1)
        pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2)]
        return mu2 * np.stack([dev[:, i, j] for i, j in pairs], axis=1)
    L = as_gradients(grad_v)
    mu2 = 2.0 * np.asarray(mu, dtype=float)
    dxx, dyy = L[:, 0, 0], L[:, 1, 1]
    third = (dxx + dyy) / 3.0
    out = np.empty((L.shape[0], 4))
    out[:, 0] = mu2 * (dxx - third)
    out[:, 1] = mu2 * (dyy - third)
    out[:, 2] = -mu2 * third
    out[:, 3] = mu2 * 0.5 * (L[:, 0, 1] + L[:, 1, 0])
    return out


class Newtonian:
    """2 mu dev(d) with a constant viscosity mu."""

    what = "the viscous term 2 mu dev d(v) : grad w; the viscous stress in fields.xdmf"

    @staticmethod
    def check(spec) -> None:
        if not spec.viscosity >= 0:
            raise SceneError("material.viscosity", f"viscosity must be >= 0, got {spec.viscosity}")
        if spec.viscous_parameters:
            raise SceneError("material.viscous_parameters", "the Newtonian law takes "
                             "material.viscosity and no other parameter")

    def __init__(self, spec, unit: bool = False):
        """`unit`: the law at viscosity 1, for a term kept at zero weight (prune=False)."""
        self.viscosity = 1.0 if unit else spec.viscosity
        self.floor_viscosity = spec.viscosity  # the least viscosity the law gives anywhere
        self.active = spec.viscosity > 0
        self.reason = f"material.viscosity = {spec.viscosity:g} Pa s"

    def stress(self, ctx, v):
        """The viscous stress of the velocity `v` as a UFL state vector (ctx.strain_vector's
        layout: [xx, yy, zz, xy], or [xx, yy, zz, xy, yz, xz] in 3-D)."""
        import ufl
        d = ctx.strain_vector(v)
        mean = (d[0] + d[1] + d[2]) / 3
        mu = self.viscosity
        return ufl.as_vector([2 * mu * (d[i] - mean) for i in range(3)]
                             + [2 * mu * d[i] for i in range(3, d.ufl_shape[0])])

"""Non-associated Mohr-Coulomb with a Jaumann rate, returned at the quadrature points: the
material the forms use (the point maths are `return_map`'s).

The return map runs inside the residual callback on the trial velocity; the committed history
changes only in `commit()`, after SNES has converged, so line searches and rejected iterates
never touch it. The Jacobian's stress block uses the tangent at the iterate where the Jacobian
is assembled (the step's start in the frozen mode): `consistent` (the return map's
derivative) or `elastic`."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hopper_fenicsx.materials import return_map as point_maths
from hopper_fenicsx.materials import return_map_3d
from hopper_fenicsx.materials.elastic import (
    elastic_stiffness,
    hooke_increment,
    lame_parameters,
)
from hopper_fenicsx.materials.history import StressHistory
from hopper_fenicsx.materials.kinematics import cell_mean_trace


class _PointMaths(NamedTuple):
    """The return map's functions for one layout of the stress state."""
    return_map: object
    consistent_tangent: object
    yield_function: object


# By the history's values per point: [xx, yy, zz, xy] of a plane or axisymmetric section,
# [xx, yy, zz, xy, yz, xz] in 3-D (both tensor shear; the region codes are shared).
POINT_MATHS = {
    4: _PointMaths(point_maths.return_map, point_maths.consistent_tangent,
                   point_maths.yield_function),
    6: _PointMaths(return_map_3d.return_map_3d, return_map_3d.consistent_tangent_3d,
                   return_map_3d.yield_function_3d),
}


def deviator(state):
    """A UFL state vector less a third of its trace on each normal component."""
    import ufl
    mean = (state[0] + state[1] + state[2]) / 3.0
    return ufl.as_vector([state[i] - mean if i < 3 else state[i]
                          for i in range(state.ufl_shape[0])])


class MohrCoulombMaterial(StressHistory):
    """Perfectly plastic Mohr-Coulomb (friction phi, dilatancy psi, cohesion c)."""

    needs_return_map = True
    # At the apex of a cohesionless cone (c = 0: the free surface, the outlet, any point
    # pulled into tension) the return map sends a whole cone of trial states to the zero
    # stress, so its derivative there is exactly zero. A dynamic scene's mass keeps the
    # matrix invertible anyway, and its Jacobian is exact everywhere. A quasi-static scene
    # has no mass: there the assembled matrix adds this fraction of the elastic stiffness
    # at the apex points only (`apex_floor`), and is exact everywhere else, so Newton still
    # converges quadratically once the active set has settled and no point stays at the
    # apex. The matrix-free exact action never carries it.
    TANGENT_FLOOR = 1e-3

    @staticmethod
    def check(spec) -> None:
        """The strength parameters' ranges (point_maths.MohrCoulomb owns them)."""
        point_maths.MohrCoulomb(E=spec.E, nu=spec.nu, phi=spec.phi, psi=spec.psi, c=spec.c,
                                tension_cutoff=spec.tension_cutoff_or_none)

    @staticmethod
    def pruning(spec) -> tuple[bool, str]:
        return True, "material.model = mohr_coulomb"

    def __init__(self, spec, ctx, convection=None, transport_weight: float = 1.0,
                 tangent: str = "consistent", apex_floor: bool = True):
        super().__init__(ctx, convection, transport_weight)
        self.spec, self.tangent_kind = spec, tangent
        self.floor = self.TANGENT_FLOOR if apex_floor else 0.0
        self.components = ctx.Q.dofmap.index_map_bs  # 4, or 6 in 3-D
        self.maths = POINT_MATHS[self.components]
        self.point_material = point_maths.MohrCoulomb(
            E=spec.E, nu=spec.nu, phi=spec.phi, psi=spec.psi, c=spec.c,
            tension_cutoff=spec.tension_cutoff_or_none)
        self.D = elastic_stiffness(spec.E, spec.nu, components=self.components)
        self.lmbda, self.shear_modulus = lame_parameters(spec.E, spec.nu)
        self.trial = ctx.function(ctx.Q, "stress")  # of the current iterate
        self.tangent = ctx.function(ctx.point_space(self.components ** 2))
        scalar = ctx.point_space(1)
        self.apex = ctx.function(scalar, "apex")  # 1 where the tangent is 0
        self.plastic_strain = ctx.function(scalar, "equivalent_plastic_strain")
        self.yielded = ctx.function(scalar, "yielded")
        self._strain = ctx.point_expression(ctx.dt * ctx.strain_vector(ctx.v))
        self._result = None
        # B-bar (ctx.volumetric == "cell_mean"): the return map sees each cell's mean
        # volumetric strain, and the residual assembles the stress with each cell's mean
        # trace (`assembled`); the history keeps the points' own stresses.
        self.cell_mean = ctx.volumetric == "cell_mean"
        self.assembled = self.trial
        if self.cell_mean:
            self._cells, self._weights = ctx.point_cells, ctx.point_weights
            self.assembled = ctx.function(ctx.Q)

    def stress(self, ctx):
        return self.assembled

    def stress_jacobian(self, ctx, trial, preconditioner: bool = False):
        """The stress block: the tangent at the iterate times the trial strain increment.

        The assembled matrix (`preconditioner`) of a quasi-static scene adds the elastic
        floor at the apex points (see TANGENT_FLOOR); the exact Jacobian's action never.
        """
        import ufl
        n = self.components
        C = ufl.as_matrix([[self.tangent[n * i + j] for j in range(n)] for i in range(n)])
        increment = ctx.dt * ctx.strain_vector(trial)
        if self.cell_mean:
            # The points' deviatoric part of the B-bar block; the cells' mean volumetric
            # part is a matrix product (model.volumetric.CellMeanVolumetric).
            increment = deviator(increment)
        d_stress = C * increment
        if self.cell_mean:
            d_stress = deviator(d_stress)
        if preconditioner and self.floor > 0:
            d_stress = d_stress + self.floor * self.apex * hooke_increment(
                increment, self.lmbda, self.shear_modulus)
        return ctx.stress_power(d_stress, ctx.w) * ctx.dx

    def _trial_stress(self):
        strain = self.ctx.point_values(self._strain)
        if self.cell_mean:
            strain = cell_mean_trace(strain, self._cells, self._weights)
        return self.values(self.start) + strain @ self.D.T

    def update(self):
        """The return map on the current iterate: the stress the residual assembles."""
        self._result = self.maths.return_map(self._trial_stress(), self.point_material)
        self.values(self.trial)[:] = self._result.stress
        if self.cell_mean:
            self.values(self.assembled)[:] = cell_mean_trace(
                self._result.stress, self._cells, self._weights)

    def update_tangent(self):
        trial = self._trial_stress()
        if self.tangent_kind == "elastic":
            C = np.broadcast_to(self.D, (trial.shape[0], *self.D.shape))
            self.apex.x.array[:] = 0.0
        else:
            C = self.maths.consistent_tangent(trial, self.point_material)
            region = self.maths.return_map(trial, self.point_material).region
            self.apex.x.array[:] = (region == point_maths.APEX).astype(float)
        self.values(self.tangent)[:] = C.reshape(-1, self.components ** 2)

    def commit(self):
        self.update()
        self.values(self.ctx.stress_n)[:] = self._result.stress
        self.plastic_strain.x.array[:] += self._result.equivalent_plastic_strain
        # "yielded": the committed stress mobilises the full strength (it lies on the yield
        # surface), whether or not this particular step flowed: the plastic zone of the state.
        stress = self._result.stress
        scale = np.linalg.norm(stress, axis=1) + self.point_material.c + 1.0
        on_surface = self.maths.yield_function(stress, self.point_material) >= -1e-6 * scale
        self.yielded.x.array[:] = (on_surface | self._result.yielded).astype(float)

    def output_fields(self) -> dict:
        return {"equivalent_plastic_strain": self.plastic_strain, "yielded": self.yielded}

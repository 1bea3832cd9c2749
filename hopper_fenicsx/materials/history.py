"""The stress history every material keeps: the committed stress s^n at the quadrature
points and the step's start state s* made from it (transport and Jaumann rotation).

Nothing here imports dolfinx: a material asks its form context (`interface.FormContext`)
for spaces, functions and point expressions."""
from __future__ import annotations

import numpy as np

from hopper_fenicsx.materials.kinematics import jaumann_update, jaumann_update_3d


def start_of_step(history: np.ndarray, grad_v_n: np.ndarray, dt: float, convection,
                  weight: float = 1.0):
    """s* = s^n - dt v^n.grad s^n + dt (w^n s^n - s^n w^n), explicit (the paper's r_n, tau).

    Both terms belong to the Eulerian description of a flowing (dynamic) scene, which passes
    its `convection` (the upwind step of `model.convection`); the Jaumann rotation uses the
    spin of v^n. A quasi-static fill is a small-displacement problem: it keeps s* = s^n, since
    rotating by the last step's spin would load a body that is at rest; it does none of this
    work (pruning), or with prune=False does it and weighs it by `weight` = 0.
    """
    transported = convection.apply(history) if convection.active else history
    if transported.shape[-1] == 6:  # a 3-D history, [xx, yy, zz, xy, yz, xz]
        transported = jaumann_update_3d(transported, grad_v_n.reshape(-1, 3, 3), dt)
    else:
        transported = jaumann_update(transported, grad_v_n.reshape(-1, 2, 2), dt)
    if weight == 1.0:
        return transported
    return history + weight * (transported - history)


class StressHistory:
    """What every material shares: the committed stress s^n at the quadrature points and
    the step's start state s* computed from it in `begin_step`."""

    def __init__(self, ctx, convection, transport_weight: float = 1.0):
        """`convection`: the stress transport of a dynamic scene (None: no transport, and
        no spin gradient compiled); `transport_weight`: 1, or 0 for a quasi-static scene
        that keeps the transport's work without its effect (prune=False)."""
        import ufl
        self.ctx, self.convection = ctx, convection
        self.transport_weight = transport_weight
        self.points = ctx.points
        # One value per stress point (the layout of the stress history's points).
        self.scalar_space = ctx.point_space(1)
        self._spin_gradient = None if convection is None else ctx.point_expression(
            ufl.grad(ctx.v_n))
        # grad v^n has gdim^2 values a point: Q's own 4 in 2-D, a space of 9 in 3-D.
        gdim = ctx.v_n.ufl_shape[0]
        self._gradient_space = None if convection is None or gdim == 2 else ctx.point_space(
            gdim * gdim)
        self.start = ctx.function(ctx.Q, "stress_start")

    @staticmethod
    def values(function) -> np.ndarray:
        bs = function.function_space.dofmap.index_map_bs
        return function.x.array.reshape(-1, bs)

    def show_committed(self):
        """Make the trial stress at dt = 0 the committed one (for post-processing)."""
        self.start.x.array[:] = self.ctx.stress_n.x.array

    def load_state(self, other) -> None:
        """Take over another material's committed internal variables (same spaces)."""
        for name, function in self.output_fields().items():
            theirs = other.output_fields().get(name)
            if theirs is not None:
                function.x.array[:] = theirs.x.array

    def begin_step(self):
        history = self.values(self.ctx.stress_base)  # s^n (BDF2: its two-level base)
        if self.convection is None:
            self.values(self.start)[:] = history
            return
        grad_v = self.ctx.point_values(self._spin_gradient, self._gradient_space)
        self.values(self.start)[:] = start_of_step(history, grad_v, float(self.ctx.dt.value),
                                                   self.convection, self.transport_weight)

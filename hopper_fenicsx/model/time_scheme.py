"""The time integrator as the step sees it: every rate equation of the model (momentum,
stress, the walls' normal gap and friction traction) is stepped as

    x^(n+1) = x_base + dt_eff * rate(x^(n+1)),

with x_base = x^n and dt_eff = dt for backward Euler (`time.scheme = "backward_euler"`,
the paper's), and for the two-step BDF2 (`"bdf2"`) at a step ratio w = dt / dt_previous

    x_base = ((1 + w)^2 x^n - w^2 x^(n-1)) / (1 + 2 w),   dt_eff = dt (1 + w) / (1 + 2 w)

(w = 1: (4 x^n - x^(n-1)) / 3 and 2 dt / 3). So the forms, the return maps and the walls'
updates are written once, for "a base and a step length", and the scheme only says what
those are. The return map then projects BDF2's trial state, which keeps its consistent
tangent (with dt_eff for dt). A step without a previous level (the first of a run or of a
scene, after a preceding scene's state) is backward Euler, BDF2's usual start.
"""
from __future__ import annotations

from dataclasses import dataclass

import dolfinx.fem

from hopper_fenicsx.scene.tables import TIME_SCHEMES

DESCRIPTION = {"backward_euler": "backward Euler (first order, the paper's)",
               "bdf2": "BDF2 (second order; its first step backward Euler)"}
assert set(DESCRIPTION) == set(TIME_SCHEMES)


@dataclass(frozen=True)
class StepWeights:
    """x_base = current x^n + previous x^(n-1), and the step length dt_eff."""
    dt_eff: float
    current: float = 1.0
    previous: float = 0.0


def step_weights(scheme: str, dt: float, dt_previous: float) -> StepWeights:
    """The weights of a step of length dt after one of dt_previous (0: none before)."""
    if scheme == "backward_euler" or dt_previous <= 0.0:
        return StepWeights(dt)
    w = dt / dt_previous
    return StepWeights(dt * (1 + w) / (1 + 2 * w), (1 + w) ** 2 / (1 + 2 * w),
                       -w * w / (1 + 2 * w))


class Levels:
    """A committed field x^n (a dolfinx Function), what the step reads as its base, and
    x^(n-1) if the scheme has two levels. With one level the base IS the committed
    Function (the same object in the forms), so backward Euler's forms are unchanged."""

    def __init__(self, committed, two_levels: bool, name: str):
        self.committed, self.name = committed, name
        space = committed.function_space
        self.previous = dolfinx.fem.Function(space) if two_levels else None
        self.base = dolfinx.fem.Function(space) if two_levels else committed

    def begin(self, weights: StepWeights) -> None:
        """base = the weights' combination of x^n and x^(n-1), before the step."""
        if self.previous is None:
            return
        self.base.x.array[:] = (weights.current * self.committed.x.array
                                + weights.previous * self.previous.x.array)

    def keep(self) -> None:
        """x^(n-1) = x^n, just before a converged step overwrites x^n."""
        if self.previous is not None:
            self.previous.x.array[:] = self.committed.x.array

    def show_committed(self) -> None:
        """base = x^n: the trial quantities at dt = 0 are the committed ones."""
        if self.previous is not None:
            self.base.x.array[:] = self.committed.x.array

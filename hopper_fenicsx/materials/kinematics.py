"""Point kinematics of the stress history, vectorised NumPy: the Jaumann rotation of a
stress by the spin of a velocity gradient. Arrays as in `return_map`: states (N, 4)
[xx, yy, zz, xy], velocity gradients (N, 2, 2) with L[n, i, j] = dv_i/dx_j."""
from __future__ import annotations

import numpy as np


def as_states(a, name="stress") -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"{name} must have shape (N, 4) [xx, yy, zz, xy], got {a.shape}")
    return a


def as_gradients(grad_v) -> np.ndarray:
    L = np.asarray(grad_v, dtype=float)
    if L.ndim != 3 or L.shape[1:] != (2, 2):
        raise ValueError(f"grad_v must have shape (N, 2, 2), got {L.shape}")
    return L


def jaumann_update(stress, grad_v, dt) -> np.ndarray:
    """(N, 4) ``s + dt (w s - s w)`` with the spin ``w = (L - L^T) / 2``.

    Sign: a stress carried by a rigid spin is ``s(t) = Q s0 Q^T`` with
    ``dQ/dt = w Q``, so ``ds/dt = w s - s w``; the Jaumann rate
    ``s° = ds/dt - w s + s w`` is zero for it, and this update adds the
    rotation part so that a constitutive law written for s° is objective.
    With ``v = omega (-y, x)`` (counter-clockwise), ``w = [[0, -omega],
    [omega, 0]]`` and the principal axes of s turn counter-clockwise with the
    body.  Forward Euler: first-order accurate; it does not preserve the
    invariants exactly (the in-plane trace is kept exactly, the squared norm
    of the in-plane deviator grows by ``1 + (2 omega dt)^2`` per step, so a
    fixed rotation angle drifts as O(dt)).  zz is untouched.
    ``dt`` is a scalar or an (N,) array.
    """
    s = as_states(stress)
    L = as_gradients(grad_v)
    wdt = 0.5 * (L[:, 1, 0] - L[:, 0, 1]) * np.asarray(dt, dtype=float)
    out = s.copy()
    d_normal = 2.0 * wdt * s[:, 3]
    out[:, 0] -= d_normal
    out[:, 1] += d_normal
    out[:, 3] += wdt * (s[:, 0] - s[:, 1])
    return out

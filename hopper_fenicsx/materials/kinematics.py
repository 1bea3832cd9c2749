"""Point kinematics of the stress history, vectorised NumPy: the Jaumann rotation of a
stress by the spin of a velocity gradient. Arrays as in `return_map`: states (N, 4)
[xx, yy, zz, xy], velocity gradients (N, 2, 2) with L[n, i, j] = dv_i/dx_j; in three
dimensions (`return_map_3d`) states (N, 6) [xx, yy, zz, xy, yz, xz] and gradients (N, 3, 3).
Shear components are tensor shear throughout."""
from __future__ import annotations

import numpy as np

_LAYOUT = {4: "[xx, yy, zz, xy]", 6: "[xx, yy, zz, xy, yz, xz]"}

# (row, column) of the six state components in the 3x3 tensor.
_TENSOR_INDEX = ((0, 1, 2, 0, 1, 0), (0, 1, 2, 1, 2, 2))


def as_states(a, name="stress", components=4) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != components:
        raise ValueError(f"{name} must have shape (N, {components}) {_LAYOUT[components]}, "
                         f"got {a.shape}")
    return a


def as_gradients(grad_v, dim=2) -> np.ndarray:
    L = np.asarray(grad_v, dtype=float)
    if L.ndim != 3 or L.shape[1:] != (dim, dim):
        raise ValueError(f"grad_v must have shape (N, {dim}, {dim}), got {L.shape}")
    return L


def tensors_3d(states: np.ndarray) -> np.ndarray:
    """(N, 3, 3) symmetric tensors of (N, 6) states [xx, yy, zz, xy, yz, xz]."""
    T = np.empty((states.shape[0], 3, 3))
    rows, cols = _TENSOR_INDEX
    T[:, rows, cols] = states
    T[:, cols, rows] = states
    return T


def states_3d(tensors: np.ndarray) -> np.ndarray:
    """(N, 6) states of (N, 3, 3) tensors, assumed symmetric (the upper triangle is read)."""
    return tensors[:, _TENSOR_INDEX[0], _TENSOR_INDEX[1]]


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


def jaumann_update_3d(stress, grad_v, dt) -> np.ndarray:
    """(N, 6) ``s + dt (w s - s w)`` with ``w = (L - L^T) / 2``, L (N, 3, 3).

    The three-dimensional form of :func:`jaumann_update`, same sign and convention
    (states [xx, yy, zz, xy, yz, xz], L[n, i, j] = dv_i/dx_j); an in-plane spin on a
    state with yz = xz = 0 gives what the 2-D update gives, to rounding. Forward Euler, so
    what is preserved is what the commutator preserves: symmetry and the trace exactly
    (the mean stress is untouched), while ``|s|^2`` grows by ``dt^2 |w s - s w|^2`` per
    step and the other invariants drift at O(dt^2) per step, O(dt) over a fixed angle.
    ``dt`` is a scalar or an (N,) array.
    """
    s = as_states(stress, components=6)
    L = as_gradients(grad_v, dim=3)
    dt = np.asarray(dt, dtype=float)
    w = 0.5 * (L - L.transpose(0, 2, 1))
    if dt.ndim:
        w *= dt[:, None, None]
    else:
        w *= dt
    ws = np.matmul(w, tensors_3d(s))
    # w s - s w = w s + (w s)^T, w being skew and s symmetric.
    return s + states_3d(ws + ws.transpose(0, 2, 1))


def cell_mean_trace(states, cells, weights) -> np.ndarray:
    """States whose trace (xx + yy + zz) is replaced by its cell's mean, the deviator kept.

    states (N, 4 or 6), the points of a quadrature space; cells (M, q): the point indices of
    each cell (ghost cells too); weights (q,): the rule's weights, summing to 1 (affine
    cells: the mean over a cell is the weighted sum of its points). The B-bar strain rate
    (docs/three-d.md, "The volumetric strain"): a cell keeps one volumetric constraint, not
    one a point, so a P2 tetrahedron does not lock in isochoric plastic flow.
    """
    out = np.array(states, dtype=float)
    trace = out[:, 0] + out[:, 1] + out[:, 2]
    by_cell = trace[cells]
    shift = np.empty_like(trace)
    shift[cells] = (by_cell @ weights)[:, None] - by_cell
    out[:, :3] += shift[:, None] / 3.0
    return out

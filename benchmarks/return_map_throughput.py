"""Throughput of the Mohr-Coulomb return map and its consistent tangent.

Run with one core:  /usr/bin/python3 benchmarks/return_map_throughput.py

The trial stresses are a realistic mix for a granular fill: compressive mean
stress, random in-plane orientation, random zz, and a deviator scaled so that
about half of the points violate the yield condition (those spread over the
plane, edge and apex regions); 2 % of the points are in tension (apex).
The 3-D lines (return_map_3d) use the same cloud turned by a random rotation
per point: the same principal values, hence the same regions, in a full
six-component state.
"""

import os

# One core: pin any threaded BLAS before NumPy is imported.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hopper_fenicsx.materials.return_map import (  # noqa: E402
    MohrCoulomb,
    consistent_tangent,
    return_map,
    yield_function,
)
from hopper_fenicsx.materials.return_map_3d import (  # noqa: E402
    consistent_tangent_3d,
    return_map_3d,
)


def trial_cloud(n: int, mat: MohrCoulomb, rng: np.random.Generator) -> np.ndarray:
    """n trial stresses, about half of them outside the yield surface, 2 % in tension."""
    p = -rng.uniform(20e3, 200e3, n)
    dev = rng.normal(size=(n, 4))
    dev[:, :3] -= dev[:, :3].mean(axis=1, keepdims=True)
    base = np.zeros((n, 4))
    base[:, :3] = p[:, None]
    # f is affine in the deviator scale t at fixed mean stress:
    # f(t) = f(base) + t * (f(base + dev) - f(base)) for t >= 0.
    f0 = yield_function(base, mat)
    f1 = yield_function(base + dev, mat)
    t_root = -f0 / (f1 - f0)
    t = t_root * rng.uniform(0.5, 1.5, n)
    trial = base + t[:, None] * dev
    # A few points in tension (a free surface opening up): apex returns.
    k = n // 50
    trial[:k, :3] = rng.uniform(0.0, 5e3, (k, 1))
    trial[:k] += 1e3 * dev[:k]
    return trial


def rotated_3d(trial: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(n, 6) states R s R^T of the (n, 4) plane states s, R random per point."""
    n = len(trial)
    Q, U = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    Q = Q * np.sign(np.diagonal(U, axis1=1, axis2=2))[:, None, :]
    T = np.zeros((n, 3, 3))
    T[:, [0, 1, 2, 0, 1], [0, 1, 2, 1, 0]] = trial[:, [0, 1, 2, 3, 3]]
    T = Q @ T @ Q.transpose(0, 2, 1)
    return T[:, [0, 1, 2, 0, 1, 0], [0, 1, 2, 1, 2, 2]]


def best_of(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    mat = MohrCoulomb(E=20e6, nu=0.3, phi=30.0, psi=5.0, c=0.0)
    rng = np.random.default_rng(1)
    turns = np.random.default_rng(2)  # its own stream: the 2-D clouds stay what they were
    print(f"material: {mat}")
    print(f"{'N':>9} {'yielded':>8} {'return_map pts/s':>18} {'tangent pts/s':>15}")
    for n in (100_000, 1_000_000):
        trial = trial_cloud(n, mat, rng)
        res = return_map(trial, mat)
        frac = res.yielded.mean()
        t_ret = best_of(lambda: return_map(trial, mat), 7 if n <= 100_000 else 3)
        t_tan = best_of(lambda: consistent_tangent(trial, mat), 5 if n <= 100_000 else 2)
        counts = np.bincount(res.region, minlength=5)
        print(f"{n:>9d} {frac:>8.3f} {n / t_ret:>18.3e} {n / t_tan:>15.3e}   regions {counts.tolist()}")
        trial3 = rotated_3d(trial, turns)
        t_ret = best_of(lambda: return_map_3d(trial3, mat), 3 if n <= 100_000 else 1)
        t_tan = best_of(lambda: consistent_tangent_3d(trial3, mat), 3 if n <= 100_000 else 1)
        print(f"{'3-D':>9} {return_map_3d(trial3, mat).yielded.mean():>8.3f} {n / t_ret:>18.3e} "
              f"{n / t_tan:>15.3e}   (return_map_3d, same principal values)")
    # Elastic and yielded points apart: a rank whose part of the mesh holds the plastic zone
    # (the outlet's, in the gate opening) does most of this work, the other waits.
    n = 100_000
    trial = trial_cloud(n, mat, rng)
    yielded = return_map(trial, mat).yielded
    for name, points in (("elastic", trial[~yielded]), ("yielded", trial[yielded])):
        t_ret = best_of(lambda: return_map(points, mat), 7)
        t_tan = best_of(lambda: consistent_tangent(points, mat), 5)
        print(f"{name:>9} {len(points):>8d} {len(points) / t_ret:>18.3e} "
              f"{len(points) / t_tan:>15.3e}   (points, points/s)")
    trial3 = rotated_3d(trial, turns)
    for name, points in (("elastic", trial3[~yielded]), ("yielded", trial3[yielded])):
        t_ret = best_of(lambda: return_map_3d(points, mat), 5)
        t_tan = best_of(lambda: consistent_tangent_3d(points, mat), 3)
        print(f"{name + ' 3-D':>11} {len(points):>6d} {len(points) / t_ret:>18.3e} "
              f"{len(points) / t_tan:>15.3e}   (points, points/s)")


if __name__ == "__main__":
    main()

"""A run's own time-discretisation error (`time.error_estimate`): its wall profiles' window
means against those of a companion run at twice its step from the same initial state, in
memory (outputs.time_error holds the means and the estimate)."""
from __future__ import annotations

import dataclasses

from hopper_fenicsx.errors import SolverError
from hopper_fenicsx.model.measures import WallStations
from hopper_fenicsx.outputs import time_error
from hopper_fenicsx.run import drive


def estimate_times(scene) -> list[float]:
    """The times a time-error estimate is stated at: the output times of the run, and its
    end."""
    end = scene.time.t_end
    return sorted({t for t in scene.output.times if 0 < t < end * (1 + 1e-12)} | {end})


def sampler(problem, stations, means, comm):
    """on_step for simulate: the committed state's wall stations into `means` (rank 0)
    at the steps its windows need. Collective: every rank decides alike from t."""
    def on_step(t):
        if not means.wants(t):
            return
        with problem.committed_state():
            rows = stations.rows(t)
        if comm.rank == 0:
            means.add(t, rows)
    return on_step


def time_error_estimate(scene, means, mesh_file, comm, log, quiet, stop_requested,
                         first, prune: bool = True) -> dict:
    """time.error_estimate: the companion run at 2 dt from the same initial state (the
    preceding scene's, rerun if this run was resumed), in memory, and the estimate
    (time_error.estimate); on rank 0. A companion that fails is reported, not fatal."""
    dt = 2 * scene.time.dt
    twin = scene.replace(time=dataclasses.replace(scene.time, dt=dt, error_estimate=False))
    label = f"{scene.name} (time-error companion, dt = {dt:g} s)"
    try:
        preceding = drive.preceding_scene(twin)
        if preceding is not None and first is None:
            first = drive.run_preceding(preceding, label, mesh_file, comm, log, quiet,
                                        stop_requested, prune)
        problem = drive.start(twin, comm, mesh_file, prune, first)
        twin_means = time_error.WindowMeans(means.times, dt=dt)
        on_step = sampler(problem, WallStations(problem), twin_means, comm)
        on_step(0.0)
        record = drive.drive(problem, label, comm, quiet, stop_requested, on_step=on_step)
    except SolverError as err:
        log(f"{label}: failed, no estimate: {err.args[0]}")
        return {"failed": str(err.args[0])[:300], "companion_dt": dt}
    log(f"{label}: {record.steps} steps, {record.iterations} iterations, "
        f"{record.runtime_s:.1f} s")
    if comm.rank != 0:
        return {}
    return {**time_error.estimate(means.profiles(), twin_means.profiles()),
            "companion_dt": dt, "window_s": means.window}

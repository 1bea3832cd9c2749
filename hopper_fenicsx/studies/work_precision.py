"""Work-precision study: what the wall pressures' error is, and what a given error costs.

    run.py study work-precision [SCENE] -o DIR [--study STUDY.toml] [--quick]

From Python: `run_study(spec, directory, comm)` with `StudySpec` (or `load_study`). The
scene runs over a window once for each setting of one knob (families h, P1, dt, rtol, mode),
the others at their base values, so a family's error is one discretisation error with the
others held. The error measures (profiles, segment forces, resultants, the discharged mass,
Janssen's model error) and the outputs (study.csv, work_precision.png, convergence.png,
report.md, runs/) are defined in docs/accuracy.md, "The work-precision study's definitions".
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopper_fenicsx.errors import SceneError, SolverError
from hopper_fenicsx.scene.geometry import BIN_WALL, HOPPER_WALL
from hopper_fenicsx.scene.spec import load_scene
from hopper_fenicsx.outputs import known_errors
from hopper_fenicsx.outputs import time_error
from hopper_fenicsx.silo.wall_measures import (compare_profiles, on_grid as _on_grid,
                                               transition_ends, wall_profiles)
from hopper_fenicsx.studies.precision_report import best as _best, fits, report

FAMILIES = ("h", "P1", "dt", "bdf2", "rtol", "mode")
# Each time integrator's order: the time reference is the finest step of the highest order.
SCHEME_ORDER = {"backward_euler": 1, "bdf2": 2}
# The measures also stated against a Richardson extrapolation (`*_rx`).
RX_MEASURES = ("segment_normal", "profile", "segment_normal_away", "profile_away",
               "transition", "discharge")


@dataclass(frozen=True)
class StudySpec:
    scene: str = "discharge"
    t_end: float = 0.3
    times: tuple = (0.05, 0.1, 0.3)
    # Pressures are compared as their mean over the `window` (s) before each time, from
    # `samples` + 1 outputs: the gate's opening sets the silo ringing at its elastic
    # fundamental (about 0.04 s here), which backward Euler damps at a rate set by dt.
    # The instantaneous values are compared too (columns `*_instant`). 0: instantaneous only.
    window: float = 0.04
    samples: int = 4
    mesh_sizes: tuple = (0.05, 0.035, 0.025, 0.0175)
    # Every output time a multiple of every dt, so that no step is cut to land on one.
    dts: tuple = (0.01, 0.005, 0.0025, 0.00125)
    rtols: tuple = (1e-6, 1e-8, 1e-11)
    p1: bool = True  # the "P1" family
    # The "bdf2" family: the dt grid (and one halving more, to be the time reference of
    # both dt families) under time.scheme = "bdf2" when the base scheme is backward Euler.
    # Backward Euler's own dt family cannot see its error on the discharge: it damps the
    # gate's elastic ringing that the equations keep (docs/accuracy.md, "The time
    # integrator").
    bdf2: bool = True
    frozen: bool = True  # the "mode" family
    # Base values of the knobs a family holds; 0: the scene's own.
    mesh_size: float = 0.0
    dt: float = 0.0
    overrides: tuple = ()  # --set-style overrides for every run

    def __post_init__(self):
        def require(ok, name, message):
            if not ok:
                raise SceneError(f"study.{name}", message)
        require(self.t_end > 0, "t_end", f"must be > 0, got {self.t_end}")
        require(all(0 < t <= self.t_end for t in self.times), "times",
                f"must lie in (0, t_end = {self.t_end}]")
        require(list(self.times) == sorted(set(self.times)), "times", "must increase")
        require(0 <= self.window <= self.times[0], "window",
                f"must lie in [0, the first time {self.times[0]:g}]")
        require(self.samples >= 1, "samples", "must be >= 1")
        for name in ("mesh_sizes", "dts", "rtols"):
            values = getattr(self, name)
            require(len(values) >= 2 and all(v > 0 for v in values), name,
                    "needs two or more values > 0")
            require(len(set(values)) == len(values), name, "has a value twice")

    @classmethod
    def from_toml(cls, path: Path, **changes) -> "StudySpec":
        try:
            data = tomllib.loads(Path(path).read_text()).get("study", {})
        except (OSError, tomllib.TOMLDecodeError) as err:
            raise SceneError("study", f"cannot read {path}: {err}") from None
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SceneError(f"study.{unknown[0]}", "is not a study key")
        data = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**{**data, **changes})

    @classmethod
    def quick(cls, scene: str = "discharge") -> "StudySpec":
        """A grid for the test suite (about a minute on one core): coarse meshes, a short
        window, no P1, rtol or mode family."""
        return cls(scene=scene, t_end=0.1, times=(0.05, 0.1), mesh_sizes=(0.1, 0.07, 0.05),
                   dts=(0.01, 0.005, 0.0025), rtols=(1e-8, 1e-11), p1=False, frozen=False,
                   mesh_size=0.1, dt=0.0025)

    def sample_times(self) -> list[float]:
        """Every output time of a run: each comparison time and its window's samples."""
        found = set()
        for t in self.times:
            for k in range(self.samples + 1 if self.window else 1):
                found.add(round(t - self.window * k / self.samples, 12))
        return sorted(x for x in found if x > 0)


@dataclass(frozen=True)
class Run:
    """One run of the study: its knobs and the families it belongs to."""
    mesh_size: float
    degree: int
    dt: float
    rtol: float
    mode: str  # "newton" | "frozen"
    scheme: str = "backward_euler"  # time.scheme
    families: tuple = ()

    @property
    def key(self) -> tuple:
        return (self.mesh_size, self.degree, self.dt, self.rtol, self.mode, self.scheme)

    @property
    def name(self) -> str:
        scheme = "" if self.scheme == "backward_euler" else f"-{self.scheme}"
        return (f"h{self.mesh_size:g}-P{self.degree}-dt{self.dt:g}-rtol{self.rtol:g}-"
                f"{self.mode}{scheme}")

    def overrides(self) -> list[str]:
        mode = (["solver.jacobian=frozen", "solver.linear=krylov"]
                if self.mode == "frozen" else [])
        return [f"geometry.mesh_size={self.mesh_size}", f"solver.degree={self.degree}",
                f"time.dt={self.dt}", f"solver.rtol={self.rtol}",
                f"time.scheme={self.scheme}", *mode]


def plan(spec: StudySpec, base) -> list[Run]:
    """The study's runs, each once, in the order they run (cheap first). `base`: the
    scene with the study's overrides, whose knobs are the base values."""
    h0, degree0, dt0, rtol0, mode0, scheme0 = base_key(spec, base)
    runs: dict[tuple, Run] = {}

    def add(family, **knobs):
        run = Run(**{**dict(mesh_size=h0, degree=degree0, dt=dt0, rtol=rtol0, mode=mode0,
                            scheme=scheme0), **knobs})
        old = runs.get(run.key)
        runs[run.key] = dataclasses.replace(run, families=(old.families if old else ())
                                            + (family,))
    for h in sorted(set(spec.mesh_sizes) | {h0}):
        add("h", mesh_size=h)
    if spec.p1 and degree0 == 2:
        for h in spec.mesh_sizes:
            add("P1", mesh_size=h, degree=1)
    for dt in sorted(set(spec.dts) | {dt0}):  # the base dt is on the line, in the grid or not
        add("dt", dt=dt)
    if spec.bdf2 and scheme0 == "backward_euler":
        for dt in sorted(set(spec.dts) | {dt0, min(spec.dts) / 2}):
            add("bdf2", dt=dt, scheme="bdf2")
    for rtol in spec.rtols:
        add("rtol", rtol=rtol)
    if spec.frozen and mode0 == "newton":
        add("mode", mode="newton")
        add("mode", mode="frozen")
    cost = lambda r: (1 / r.mesh_size) ** 2 * (2 if r.degree == 2 else 1) / r.dt  # noqa: E731
    return sorted(runs.values(), key=cost)


def base_key(spec: StudySpec, base) -> tuple:
    return Run(mesh_size=spec.mesh_size or base.geometry.mesh_size, degree=base.solver.degree,
               dt=spec.dt or base.time.dt, rtol=base.solver.rtol,
               mode="frozen" if base.solver.jacobian == "frozen" else "newton",
               scheme=base.time.scheme).key


def reference_of(family: str, runs: list[Run], completed=lambda run: True) -> Run | None:
    """The run a family measures its members against: its finest member that completed
    (P1 against P2's finest); None if none did."""
    def finest(members, key):
        done = [r for r in members if completed(r)]
        return min(done, key=key) if done else None
    members = [r for r in runs if family in r.families]
    if family in ("h", "P1"):
        return finest([r for r in runs if "h" in r.families], lambda r: r.mesh_size)
    if family in ("dt", "bdf2"):  # every dt family against the best of them
        return finest([r for r in runs if {"dt", "bdf2"} & set(r.families)],
                      lambda r: (-SCHEME_ORDER[r.scheme], r.dt))
    if family == "rtol":
        return finest(members, lambda r: r.rtol)
    return finest([r for r in members if r.mode == "newton"], lambda r: 0)


# ----------------------------------------------------------------------------- data
def window_mean(rows: list[dict], t: float, spec: StudySpec) -> dict:
    """Per wall: the profiles averaged over the window before t (the trapezoid rule over
    its samples, which are the run's own stations at every sample time)."""
    if not spec.window:
        return wall_profiles(rows, t)
    times = [round(t - spec.window * k / spec.samples, 12) for k in range(spec.samples + 1)]
    sampled = [wall_profiles(rows, x) for x in sorted(times)]
    weights = np.full(len(sampled), 1.0)
    weights[[0, -1]] = 0.5
    weights /= weights.sum()
    out = {}
    for wall, (s, _, _) in sampled[-1].items():
        p = sum(w * prof[wall][1] for w, prof in zip(weights, sampled))
        tau = sum(w * prof[wall][2] for w, prof in zip(weights, sampled))
        out[wall] = (s, p, tau)
    return out


def discharged_mass(history: list[dict]) -> float:
    """The mass through the outlet over the run (kg per metre depth), from the accepted
    steps' rates (the rate is piecewise constant over a backward Euler step)."""
    rows = [h for h in history if int(h["converged"]) == 1]
    return float(sum(h["discharge_rate"] * h["dt"] for h in rows))


def janssen_model_error(rows: list[dict], scene) -> float:
    """The filled state (t = 0) against Janssen over 25-75% of the fill's depth (bin wall)."""
    from hopper_fenicsx.silo.references import janssen_pressure
    geometry, material = scene.silo_geometry(), scene.material
    name = scene.boundary_with_role(BIN_WALL)
    wall = [r for r in rows if r["wall"] == name and abs(r["time"]) < 1e-12]
    if not wall or name is None or geometry is None:
        return math.nan
    y = np.array([r["y"] for r in wall])
    p = np.array([r["p_n_facet"] for r in wall])
    depth = geometry.top_y - y
    band = (depth >= 0.25 * geometry.fill_height) & (depth <= 0.75 * geometry.fill_height)
    mu_w = scene.wall_friction(BIN_WALL)
    janssen = janssen_pressure(depth[band], material.rho, scene.loading.gravity,
                               geometry.hydraulic_radius, mu_w, material.lateral_pressure_ratio)
    return float(np.max(np.abs(p[band] - janssen) / janssen))


@dataclass
class Outcome:
    """What one run gives the study (rank 0 holds the data)."""
    run: Run
    ok: bool
    message: str = ""
    dofs: int = 0
    steps: int = 0
    iterations: int = 0
    retries: int = 0
    wall_s: float = math.nan
    cpu_s: float = math.nan
    profiles: dict = dataclasses.field(default_factory=dict)  # t -> wall -> (s, p, tau)
    instant: dict = dataclasses.field(default_factory=dict)  # the same, not window means
    discharged: float = math.nan
    janssen: float = math.nan
    switch: float = math.nan  # the design report's switch pressure (Pa; design.py)
    ends: dict = dataclasses.field(default_factory=dict)  # wall -> transition at s = 0?


def switch_pressure(rows: list[dict], scene) -> float:
    """The design report's switch pressure over the run's output times (design.DesignCheck:
    the largest discharge pressure just below the transition, without the corner's share
    of the wall), NaN where the report does not apply: how far the peak the report compares
    with EN 1991-4 depends on the mesh."""
    from hopper_fenicsx.silo import design
    if not design.applies(scene):
        return math.nan
    return design.DesignCheck(scene, rows).switch()[0]


def execute(run: Run, spec: StudySpec, directory: Path, comm) -> Outcome:
    from mpi4py import MPI
    from hopper_fenicsx.run.runner import run_scene
    from hopper_fenicsx.outputs.io import read_csv
    window = [f"time.t_end={spec.t_end}",
              "output.times=[" + ", ".join(f"{t:.12g}" for t in spec.sample_times()) + "]",
              "output.xdmf=false", "output.figures=false", "output.checkpoint_every=0"]
    scene = load_scene(spec.scene, [*spec.overrides, *window, *run.overrides()])
    comm.Barrier()
    start, cpu = time.perf_counter(), time.process_time()
    try:
        result = run_scene(scene, directory / run.name, comm, quiet=True)
    except SolverError as err:
        return Outcome(run, ok=False, message=str(err).splitlines()[0][:300])
    wall_s = comm.allreduce(time.perf_counter() - start, op=MPI.MAX)
    cpu_s = comm.allreduce(time.process_time() - cpu)
    outcome = Outcome(run, ok=True, dofs=int(result.summary["dofs"]),
                      steps=int(result.summary["steps"]),
                      iterations=int(result.summary["iterations"]),
                      retries=int(result.summary["retries"]), wall_s=wall_s, cpu_s=cpu_s)
    if comm.rank == 0:
        rows = read_csv(result.directory / "wall_pressure.csv")
        outcome.instant = {t: wall_profiles(rows, t) for t in spec.times}
        outcome.profiles = {t: window_mean(rows, t, spec) for t in spec.times}
        outcome.discharged = discharged_mass(read_csv(result.directory / "history.csv"))
        outcome.janssen = janssen_model_error(rows, scene)
        outcome.switch = switch_pressure(rows, scene)
        geometry = scene.silo_geometry()
        walls = [scene.boundary_with_role(role) for role in (BIN_WALL, HOPPER_WALL)]
        if geometry is not None and all(walls):
            outcome.ends = transition_ends(rows, walls, geometry.transition_y)
    result.problem = None  # free the PETSc objects before the next run
    return outcome


# ----------------------------------------------------------------------------- errors
def errors(outcome: Outcome, reference: Outcome) -> dict:
    """The error measures of `outcome` against `reference` (see the module docstring):
    per wall the worst over the output times, and the summary measures (`segment_normal`,
    `profile`: the worse wall) also at each output time, `segment_normal@T`."""
    out = {}
    walls = sorted(set.intersection(*(set(p) for p in reference.profiles.values())))
    measures = ("profile", "corner", "segment_normal", "segment_shear", "resultant_normal",
                "resultant_shear", "segment_normal_away", "profile_away", "transition")
    summary = ("segment_normal", "profile", "segment_normal_away", "profile_away")
    for t, walls_at_t in reference.profiles.items():
        at_t = {}
        for wall in walls:
            value = compare_profiles(outcome.profiles[t][wall], walls_at_t[wall],
                                     reference.ends.get(wall))
            for k in measures:
                if k in value:
                    key = f"{k}_{wall}"
                    out[key] = max(out.get(key, 0.0), value[k])
            at_t[wall] = value
        for k in summary:
            out[f"{k}@{t:g}"] = max(at_t[w][k] for w in walls)
    for k in summary:
        out[k] = max(out[f"{k}_{w}"] for w in walls)
    if any(f"transition_{w}" in out for w in walls):
        out["transition"] = max(out.get(f"transition_{w}", 0.0) for w in walls)
    out["discharge"] = (abs(outcome.discharged - reference.discharged)
                        / max(abs(reference.discharged), 1e-300)
                        if reference.discharged else math.nan)
    return out


def extrapolated(levels: list[tuple[float, Outcome]]) -> tuple[float, Outcome] | None:
    """Richardson's extrapolation from the three finest (step, outcome) levels of a
    family: (order, an Outcome holding the extrapolated profiles and discharged mass), or
    None unless the differences between levels shrink at an order between 0.5 and 4.

    The order is the one of the wall-pressure profiles as a whole (every wall and output
    time on the finest level's grid): p = log(|Q1 - Q2| / |Q2 - Q3|) / log(r)."""
    usable = sorted((lv for lv in levels if lv[1].ok and lv[1].profiles), key=lambda lv: lv[0])
    if len(usable) < 3:
        return None
    (h3, fine), (h2, middle), (h1, coarse) = usable[:3]
    grid = {t: {w: prof[0] for w, prof in walls.items()} for t, walls in fine.profiles.items()}

    def vector(outcome):
        return np.concatenate([np.concatenate(_on_grid(outcome.profiles[t][w], s))
                               for t, walls in grid.items() for w, s in sorted(walls.items())])
    q1, q2, q3 = vector(coarse), vector(middle), vector(fine)
    d1, d2 = np.linalg.norm(q1 - q2), np.linalg.norm(q2 - q3)
    if not (d1 > 0 and d2 > 0):
        return None
    ratio = math.sqrt((h1 / h2) * (h2 / h3))
    order = math.log(d1 / d2) / math.log(ratio)
    if not 0.5 <= order <= 4.0:
        return None
    factor = 1.0 / ((h2 / h3) ** order - 1.0)
    profiles = {}
    for t, walls in grid.items():
        profiles[t] = {}
        for w, s in walls.items():
            p3, tau3 = _on_grid(fine.profiles[t][w], s)
            p2, tau2 = _on_grid(middle.profiles[t][w], s)
            profiles[t][w] = (s, p3 + factor * (p3 - p2), tau3 + factor * (tau3 - tau2))
    discharged = fine.discharged + factor * (fine.discharged - middle.discharged)
    return order, Outcome(fine.run, ok=True, profiles=profiles, discharged=discharged,
                          ends=fine.ends)


def run_study(spec: StudySpec, directory: Path, comm=None, log=print) -> list[dict]:
    """Run every run of `plan`, measure each against its families' references and write
    study.csv, work_precision.png, convergence.png and report.md in `directory` (rank 0).
    Returns the rows of study.csv (on every rank)."""
    from mpi4py import MPI
    comm = comm or MPI.COMM_WORLD
    say = log if comm.rank == 0 else (lambda *a, **k: None)
    directory = Path(directory)
    base = load_scene(spec.scene, list(spec.overrides))
    runs = plan(spec, base)
    if comm.rank == 0:
        (directory / "runs").mkdir(parents=True, exist_ok=True)
    comm.Barrier()
    outcomes = {}
    started = time.perf_counter()
    for i, run in enumerate(runs, 1):
        outcome = execute(run, spec, directory / "runs", comm)
        outcomes[run.key] = outcome
        state = (f"{outcome.dofs} dofs, {outcome.steps} steps, {outcome.wall_s:.1f} s"
                 if outcome.ok else f"failed: {outcome.message}")
        say(f"study: run {i}/{len(runs)} {run.name} ({', '.join(run.families)}): {state}",
            flush=True)
    richardson = extrapolations(spec, runs, outcomes) if comm.rank == 0 else {}
    rows = table(runs, outcomes, base_key(spec, base), richardson)
    elapsed = time.perf_counter() - started
    if comm.rank == 0:
        from hopper_fenicsx.studies import figures as study_figures
        from hopper_fenicsx.outputs import io
        io.write_csv(directory / "study.csv", list(rows[0]), rows)
        study_figures.plot_work_precision(directory / "work_precision.png", rows)
        study_figures.plot_convergence(directory / "convergence.png", rows, fits(rows))
        orders = {family: found[0] for family, found in richardson.items()}
        key = base_key(spec, base)
        (directory / "report.md").write_text(report(spec, base, key, rows, outcomes, elapsed,
                                                    comm.size, orders))
        io.write_json(directory / "known_errors.json", known_errors.build(
            base, rows, study_window(spec), _best))
    say(f"study: {len(runs)} runs in {elapsed:.0f} s; output in {directory}")
    return comm.bcast(rows, root=0)


def extrapolations(spec: StudySpec, runs: list[Run], outcomes: dict) -> dict:
    """family -> (order, extrapolated Outcome) for the h and dt families where Richardson
    applies (see `extrapolated`), from the grid's own levels (a base value off the grid's
    ratio is left out); P1 is measured against h's."""
    out = {}
    # Time's limit from the second-order family when the study has one (backward Euler's
    # own levels converge to its damped ringing, not to the equations' solution).
    second = any("bdf2" in r.families for r in runs)
    time_family = "bdf2" if second else "dt"
    time_grid = (*spec.dts, min(spec.dts) / 2) if second else spec.dts
    for family, knob, grid in (("h", "mesh_size", spec.mesh_sizes),
                               (time_family, "dt", time_grid)):
        levels = [(getattr(r, knob), outcomes[r.key]) for r in runs
                  if family in r.families and any(math.isclose(getattr(r, knob), g)
                                                  for g in grid)]
        found = extrapolated(levels)
        if found is not None:
            out[family] = found
    if "h" in out:
        out["P1"] = out["h"]
    if time_family in out:
        out["dt"] = out[time_family]
    return out


def table(runs: list[Run], outcomes: dict, base_key: tuple, richardson: dict) -> list[dict]:
    """study.csv's rows: a run per family it belongs to, with its errors against that
    family's reference and (columns `*_rx`) against its Richardson extrapolation where
    there is one (rank 0; other ranks get rows without errors). `base_key`: the run at
    every family's base values (the scene's defaults unless the study moves them)."""
    rows = []
    for run in runs:
        outcome = outcomes[run.key]
        for family in run.families:
            reference = reference_of(family, runs, lambda r: outcomes[r.key].ok)
            ref_outcome = outcomes[reference.key] if reference else Outcome(run, ok=False)
            row = {"family": family, "mesh_size": run.mesh_size, "degree": run.degree,
                   "dt": run.dt, "rtol": run.rtol, "mode": run.mode,
                   "reference": int(reference is not None and run.key == reference.key),
                   "completed": int(outcome.ok),
                   "base": int(run.key == base_key),
                   "dofs": outcome.dofs, "steps": outcome.steps,
                   "iterations": outcome.iterations, "retries": outcome.retries,
                   "wall_s": outcome.wall_s, "cpu_s": outcome.cpu_s,
                   "janssen_model": outcome.janssen, "switch_pa": outcome.switch}
            if outcome.ok and ref_outcome.ok and outcome.profiles:
                row.update(errors(outcome, ref_outcome))
            if family in ("dt", "bdf2") and outcome.ok and outcome.profiles:
                row.update(_time_error_estimate(run, runs, outcomes))
                instant = errors(dataclasses.replace(outcome, profiles=outcome.instant),
                                 dataclasses.replace(ref_outcome, profiles=ref_outcome.instant))
                row.update({f"{k}_instant": v for k, v in instant.items()
                            if k in ("segment_normal", "profile") or "@" in k})
                if family in richardson:
                    against = errors(outcome, richardson[family][1])
                    row.update({f"{k}_rx": v for k, v in against.items()
                                if k in RX_MEASURES or "@" in k})
            rows.append(row)
    columns = sorted({k for r in rows for k in r}, key=lambda k: _column_rank(k))
    return [{k: r.get(k, math.nan) for k in columns} for r in rows]


def _time_error_estimate(run: Run, runs: list[Run], outcomes: dict) -> dict:
    """What `time.error_estimate` would state for this run: its window means against the
    dt family's run at twice its step (time_error.estimate), as `estimate_M@T`."""
    twin = next((r for r in runs if {"dt", "bdf2"} & set(r.families)
                 and r.scheme == run.scheme and math.isclose(r.dt, 2 * run.dt)
                 and r.mesh_size == run.mesh_size and outcomes[r.key].ok
                 and outcomes[r.key].profiles), None)
    if twin is None:
        return {}
    found = time_error.estimate(outcomes[run.key].profiles, outcomes[twin.key].profiles)
    out = {f"estimate_{m}": found[m] for m in ("segment_normal", "profile")}
    for t, values in found["at"].items():
        out.update({f"estimate_{m}@{t}": values[m] for m in ("segment_normal", "profile")})
    return out


def study_window(spec: StudySpec) -> str:
    """How the study measured, in a line (known_errors.json's `window`)."""
    changed = f" with {' '.join(spec.overrides)}" if spec.overrides else ""
    return (f"work-precision study of {spec.scene}{changed}: t = 0 to {spec.t_end:g} s, "
            f"pressures as means over the "
            f"{spec.window:g} s before t = {', '.join(f'{t:g}' for t in spec.times)} s, the worst "
            "time and wall; `segment_normal`: the worst of ten wall segments' normal force, "
            "`profile`: the RMS of the facet-mean normal pressure without the ends, each "
            "relative to the wall's largest; spatial at the study's base dt, temporal on its "
            "base mesh, against Richardson's extrapolation where there was one")


def _column_rank(key: str):
    first = ["family", "mesh_size", "degree", "dt", "rtol", "mode", "reference", "completed",
             "dofs", "steps", "iterations", "retries", "wall_s", "cpu_s", "segment_normal",
             "profile", "discharge", "janssen_model"]
    return (first.index(key), key) if key in first else (len(first), key)


def main(argv: list[str]) -> int:
    """`run.py study work-precision [SCENE] -o DIR [--study FILE] [--quick] [--set ...]`."""
    parser = argparse.ArgumentParser(prog="run.py study work-precision",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("scene", nargs="?", default="discharge")
    parser.add_argument("-o", "--output", required=True)
    parser.add_argument("--study", help="a study TOML ([study] keys of StudySpec)")
    parser.add_argument("--quick", action="store_true", help="the test suite's small grid")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="a scene override for every run")
    args = parser.parse_args(argv)
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    try:
        changes = dict(scene=args.scene, overrides=tuple(args.overrides))
        if args.study:
            spec = StudySpec.from_toml(Path(args.study), **changes)
        elif args.quick:
            spec = dataclasses.replace(StudySpec.quick(args.scene),
                                       overrides=tuple(args.overrides))
        else:
            spec = StudySpec(**changes)
        load_scene(spec.scene, list(spec.overrides))  # a bad scene: exit 2 before any run
        output = Path(args.output)
        taken = comm.bcast(output.exists() and not (output.is_dir() and
                                                    not any(output.iterdir()))
                           if comm.rank == 0 else None, root=0)
        if taken:  # never replace what the study did not make
            raise SceneError("-o", f"{output} exists and is not an empty folder; a study "
                             "writes into a new or empty folder")
        run_study(spec, output, comm)
    except SceneError as err:
        if comm.rank == 0:
            print(f"error: {err}", file=sys.stderr, flush=True)
        return 2
    return 0

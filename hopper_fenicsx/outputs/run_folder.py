"""The run folder: one owner of `run.py SCENE -o DIR`'s output contract.

A run opens it (staged as DIR.partial), writes into it at every output time and checkpoint,
and closes it with its summary (DIR), or keeps it as DIR.failed. `files()` is the list of
what it writes, read off the same decisions the writing takes, so `--explain` cannot drift
from what a run leaves (test_fill and test_discharge compare it with their folders).
"""
from __future__ import annotations

from pathlib import Path

from hopper_fenicsx.model.stations_3d import wall_stations
from hopper_fenicsx.outputs import checkpoint, io, report
from hopper_fenicsx.outputs.figures import planned_figures


def files(problem) -> list[tuple[str, str]]:
    """The files a run of `problem`'s scene writes, each with what it holds."""
    scene, output = problem.scene, problem.scene.output
    walls = ", ".join(b.name for b in problem.walls) or "none"
    gdim = problem.mesh.geometry.dim
    out = []
    if output.xdmf:
        out.append(("fields.xdmf", ", ".join(io.FieldWriter.field_names(problem))))
    out += [("wall_pressure.csv", f"walls {walls}: {', '.join(io.wall_columns(gdim))}"),
            ("reactions.csv", f"{', '.join(b.name for b in problem.boundaries)}: "
             f"{', '.join(io.reaction_columns(gdim))}"),
            ("history.csv", ", ".join(io.HISTORY_COLUMNS) + (
                " (cfl, kinetic_energy empty: no inertia)" if scene.loading.quasi_static
                else ""))]
    if output.residuals:
        out.append(("residuals.csv", ", ".join(io.RESIDUAL_COLUMNS)))
    out += [("summary.json", "counts, times, equilibrium error, terms, what was left out, "
             "stated errors"), ("scene.toml", "the scene as run"),
            (checkpoint.FILE, "the committed state, for --resume")]
    written = report.kind(scene)
    if written:
        out.append(("report.md", "the bin wall around the circumference against EN 1991-4's "
                    "filling and eccentric-discharge pressures" if written == "round_3d" else
                    "the wall pressures against EN 1991-4, zone by zone"))
    figures = planned_figures(scene, [b.name for b in problem.walls], gdim)
    if figures and written:
        figures.append("eccentric.png" if written == "round_3d" else "design.png")
    if figures:
        out.append(("figures/", ", ".join(figures)))
    return out


class RunFolder:
    """The output of one run: its staging folder, the rows and fields written at each
    output time, the checkpoint's share of them, and the files written at the end."""

    def __init__(self, directory, comm, resume: bool = False):
        self.comm, self.resume = comm, resume
        self.staged = io.StagedDirectory(Path(directory), comm, resume=resume)
        self.path = self.staged.path
        self.fields = None
        self.wall_rows, self.reaction_rows, self.written = [], [], []

    def open(self, problem, extra: dict, log) -> None:
        """Start writing `problem`'s run: scene.toml, the fields' file, the wall stations;
        `extra`: what a checkpoint kept of the rows so far (a resumed run)."""
        self.problem = problem
        if self.comm.rank == 0:
            (self.path / "scene.toml").write_text(problem.scene.to_toml())
        if problem.scene.output.xdmf:
            self.fields = io.FieldWriter(problem, self.path / "fields.xdmf",
                                         append=bool(extra.get("written")), log=log)
        self.stations = wall_stations(problem)
        self.wall_rows = extra.get("wall_rows", [])
        self.reaction_rows = extra.get("reaction_rows", [])
        self.written = extra.get("written", [])

    def output(self, t: float) -> None:
        """The committed state at output time t: wall rows, reactions, fields; the CSVs."""
        problem = self.problem
        with problem.committed_state():
            self.wall_rows.extend(self.stations.rows(t))
            self.reaction_rows.extend(io.reaction_rows(problem, t))
            if self.fields is not None:
                self.fields.write(t)
        self.written.append(t)
        if self.comm.rank == 0:
            gdim = problem.mesh.geometry.dim
            io.write_csv(self.path / "wall_pressure.csv", io.wall_columns(gdim), self.wall_rows)
            io.write_csv(self.path / "reactions.csv", io.reaction_columns(gdim),
                         self.reaction_rows)

    def checkpoint(self, loop_state: dict, extra: dict) -> None:
        state = {"wall_rows": self.wall_rows, "reaction_rows": self.reaction_rows,
                 "written": self.written, **extra}
        checkpoint.write(self.path, self.problem, loop_state,
                         state if self.comm.rank == 0 else {})

    def close_fields(self) -> None:
        if self.fields is not None:
            self.fields.close()

    def interrupted(self, history: list) -> Path:
        """A run stopped by a signal: what it has, resumable, stays in DIR.partial."""
        self.close_fields()
        if self.comm.rank == 0:
            io.write_history(self.path, self.problem.scene.output, history)
        return self.path

    def failed(self, last_good: float | None, history: list) -> Path:
        """A step that failed: the last good state made readable, the folder DIR.failed."""
        if last_good is not None and last_good > 0 and (
                not self.written or self.written[-1] < last_good):
            self.output(last_good)
        self.close_fields()
        if self.comm.rank == 0:
            io.write_history(self.path, self.problem.scene.output, history)
        return self.staged.fail()

    def finish(self, summary: dict, history: list, flow: dict | None) -> Path:
        """history.csv, summary.json, the figures and report.md; DIR takes the folder."""
        scene = self.problem.scene
        if self.comm.rank == 0:
            io.write_history(self.path, scene.output, history)
            io.write_json(self.path / "summary.json", summary)
            if scene.output.figures:
                from hopper_fenicsx.outputs.figures import write_run_figures
                write_run_figures(self.path / "figures", self.wall_rows, history, scene)
            report.write_report(self.path, scene, self.wall_rows, figure=scene.output.figures,
                                flow=flow)
        return self.staged.succeed()

    def discard(self) -> None:
        self.staged.discard()

    def fail_early(self) -> Path:
        """A failure before any output time (the preceding scene's): DIR.failed."""
        return self.staged.fail()

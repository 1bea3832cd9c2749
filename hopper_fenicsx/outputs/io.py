"""What a run writes: the output contract of `run.py SCENE -o DIR`.

A run writes into a staging folder next to DIR and moves it into place only when it
succeeds, so a failed run never overwrites earlier output; a failed run's partial output is
kept as DIR.failed. Only rank 0 touches the file system (XDMF is collective, by dolfinx).
"""
from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import dolfinx.fem

from hopper_fenicsx.platform import compat
from hopper_fenicsx.model import forms
from hopper_fenicsx.errors import SceneError

WALL_COLUMNS = ["time", "wall", "x", "y", "s", "p_n", "tau", "v_n", "v_t", "slip",
                "p_n_facet", "tau_facet"]
# One row per boundary per output time: the force it exerts on the material (N/m), see
# measures.Reaction for the normal and tangential parts' signs.
REACTION_COLUMNS = ["time", "boundary", "Fx", "Fy", "F_normal", "F_tangential"]
# A 3-D scene's (model.stations_3d, measures.Reaction3D): z is up, theta the angle around
# the z axis (degrees from +x), s the depth below the wall's top.
WALL_COLUMNS_3D = ["time", "wall", "x", "y", "z", "theta", "s", "p_n", "tau", "v_n", "v_t",
                   "slip", "p_n_facet", "tau_facet"]
REACTION_COLUMNS_3D = ["time", "boundary", "Fx", "Fy", "Fz", "F_normal", "F_tangential"]


def wall_columns(gdim: int) -> list[str]:
    return WALL_COLUMNS_3D if gdim == 3 else WALL_COLUMNS


def reaction_columns(gdim: int) -> list[str]:
    return REACTION_COLUMNS_3D if gdim == 3 else REACTION_COLUMNS
# One row per attempted step: a retried step appears with converged = 0 and its reason.
HISTORY_COLUMNS = ["step", "time", "dt", "converged", "reason", "iterations", "residual",
                   "residual_evaluations", "jacobian_assemblies", "factorisations",
                   "linear_iterations", "seconds",
                   "assembly_seconds", "solve_seconds", "return_map_seconds",
                   "last_contraction", "continuation", "newton_redo", "cfl", "discharge_rate",
                   "inflow_rate", "kinetic_energy"]
# output.residuals: one row per SNES iteration of every attempted step (norm 0 is the start).
RESIDUAL_COLUMNS = ["step", "time", "dt", "converged", "iteration", "norm", "contraction"]


def residual_rows(history: list[dict]) -> list[dict]:
    """The per-iteration residual norms of the steps in `history` (see RESIDUAL_COLUMNS)."""
    rows = []
    for h in history:
        norms = h.get("norms", ())
        for k, norm in enumerate(norms):
            contraction = norm / norms[k - 1] if k and norms[k - 1] else None  # no NaN written
            rows.append({"step": h["step"], "time": h["time"], "dt": h["dt"],
                         "converged": h["converged"], "iteration": k, "norm": norm,
                         "contraction": contraction})
    return rows


MARKER = ".hopper-fenicsx-output"  # in every folder this program makes, and only there


def _ours(path: Path) -> bool:
    """Whether `path` is a folder this program made (it holds the marker file)."""
    return path.is_dir() and not path.is_symlink() and (path / MARKER).is_file()


def _may_replace(path: Path) -> bool:
    """Nothing there, an empty folder, or a folder of ours: replacing it loses no user data."""
    if not os.path.lexists(path):
        return True
    if path.is_symlink() or not path.is_dir():
        return False
    return _ours(path) or not any(path.iterdir())


def _remove(path: Path) -> None:
    """Remove a folder of ours (or an empty one); anything else is left alone."""
    if _ours(path):
        shutil.rmtree(path)
    elif path.is_dir() and not path.is_symlink() and not any(path.iterdir()):
        path.rmdir()


class StagedDirectory:
    """DIR.partial while running; DIR on success (replacing the old one); DIR.failed else.

    Only folders that carry this program's marker file (or empty ones) are ever replaced or
    deleted. Anything else in the way (a user's folder or file at DIR, DIR.partial,
    DIR.failed or DIR.old) is a SceneError on `-o` before anything is written.
    """

    def __init__(self, target: Path, comm, resume: bool = False):
        """`resume`: go on in DIR.partial if it holds a checkpoint, else in a copy of DIR
        (a finished run, to be extended); SceneError on --resume if neither has one."""
        self.comm = comm
        error = None
        if comm.rank == 0:
            try:
                self.target = self.check(Path(target))
                self.path = self._sibling("partial")
                if resume:
                    self._resume()
                else:
                    _remove(self.path)
                    (self.path / "figures").mkdir(parents=True)
                    (self.path / MARKER).write_text("made by hopper-fenicsx: safe to replace\n")
            except SceneError as err:
                error = err
            except OSError as err:
                error = SceneError("-o", f"cannot make the output folder next to {target}: "
                                   f"{err.strerror or err}")
        error = comm.bcast(error, root=0)
        if error is not None:
            raise error
        self.target = Path(comm.bcast(str(self.target) if comm.rank == 0 else None, root=0))
        self.path = self._sibling("partial")
        comm.Barrier()

    def _resume(self) -> None:
        from hopper_fenicsx.outputs.checkpoint import FILE
        if _ours(self.path) and (self.path / FILE).is_file():
            return
        if _ours(self.target) and (self.target / FILE).is_file():
            _remove(self.path)
            shutil.copytree(self.target, self.path, symlinks=True)
            return
        raise SceneError("--resume", f"neither {self.path} nor {self.target} holds a "
                         "checkpoint of this program's")

    @staticmethod
    def check(target: Path) -> Path:
        """The absolute output folder, if every path this run may replace is replaceable."""
        target = Path(os.path.abspath(target))
        if target.parent == target:
            raise SceneError("-o", f"{target} is a file system root, not an output folder")
        for path in [target] + [target.with_name(f"{target.name}.{s}")
                                for s in ("partial", "failed", "old")]:
            if not _may_replace(path):
                what = "file" if os.path.lexists(path) and not path.is_dir() else "folder"
                raise SceneError("-o", f"{path} is a {what} this program did not make; it is "
                                 "never replaced: choose another output folder or move it")
        if os.path.lexists(target.parent) and not target.parent.is_dir():
            raise SceneError("-o", f"{target.parent} is not a folder")
        return target

    def _sibling(self, suffix: str) -> Path:
        return self.target.with_name(f"{self.target.name}.{suffix}")

    def succeed(self) -> Path:
        self.comm.Barrier()
        if self.comm.rank == 0:
            old = self._sibling("old")
            _remove(old)
            if os.path.lexists(self.target):
                self.target.rename(old)
            self.path.rename(self.target)
            _remove(old)
        self.comm.Barrier()
        return self.target

    def discard(self) -> None:
        """Remove the staging folder: the run stopped before it produced anything (a scene
        error found only once the mesh is read), so there is nothing to keep."""
        self.comm.Barrier()
        if self.comm.rank == 0:
            _remove(self.path)
        self.comm.Barrier()

    def fail(self) -> Path:
        failed = self._sibling("failed")
        self.comm.Barrier()
        if self.comm.rank == 0:
            _remove(failed)
            if os.path.lexists(failed):  # a user's folder appeared meanwhile: keep ours
                failed = self.path
            else:
                self.path.rename(failed)
        failed = Path(self.comm.bcast(str(failed) if self.comm.rank == 0 else None, root=0))
        self.comm.Barrier()
        return failed


class FieldWriter:
    """fields.xdmf: velocity (P1), the total stress's components and mean pressure (cell
    averages), and with a viscosity the viscous part's components."""

    COMPONENTS = ("xx", "yy", "zz", "xy")
    COMPONENTS_3D = ("xx", "yy", "zz", "xy", "yz", "xz")  # model.forms' 3-D state layout

    @classmethod
    def components(cls, problem) -> tuple:
        return cls.COMPONENTS_3D if problem.mesh.geometry.dim == 3 else cls.COMPONENTS

    DATA = "fields"  # the folder of dolfinx's own file pair (one grid per field)

    def __init__(self, problem, path: Path, append: bool = False, log=None):
        """`path`: the XDMF a user opens (DIR/fields.xdmf): one mesh, every field, a time
        series, as ParaView's default reader shows it. dolfinx writes one grid per field
        into DIR/fields/fields.xdmf and .h5; after each output time rank 0 rewrites `path`
        over the same data. `append`: go on writing a resumed run's files. They are open
        only while an output time is written, so a killed run leaves them whole; a pair
        that a kill did damage is set aside (fields/damaged.*) and begun anew."""
        mesh = problem.mesh
        comm = mesh.comm
        self.problem, self.path = problem, Path(path)
        self.data = self.path.parent / self.DATA / self.path.name
        if comm.rank == 0:
            self.data.parent.mkdir(exist_ok=True)
        comm.Barrier()
        if append:
            try:
                compat.xdmf_file(comm, self.data, "a").close()
            except RuntimeError:
                if comm.rank == 0:
                    for suffix in (".xdmf", ".h5"):
                        part = self.data.with_suffix(suffix)
                        if part.exists():
                            part.rename(part.with_name(f"damaged{suffix}"))
                comm.Barrier()
                if log is not None:
                    log("the fields' file was damaged by the interruption: set aside as "
                        "fields/damaged.xdmf; the fields from here on are in a new one")
                append = False
        if not append:
            with compat.xdmf_file(comm, self.data, "w") as file:
                file.write_mesh(mesh)
        self.velocity = dolfinx.fem.Function(compat.vector_space(mesh, 1), name="velocity")
        cell_space = compat.scalar_space(mesh, "DG", 0)
        self.pressure = dolfinx.fem.Function(cell_space, name="mean_pressure")
        # The total stress is the rate-independent history plus the viscous stress of the
        # velocity (the committed one: this writes inside committed_state()), as in the
        # residual's "stress" and "viscous" terms; what the walls and supports carry.
        stresses = {"stress": problem.stress_n}
        if problem.plan.needed("viscous"):  # written only where it exists
            law = forms.rate_law_for(problem.scene, problem.plan)
            stresses = {"stress": forms.total_stress(problem.stress_n, law, problem.ctx, problem.v),
                        "viscous_stress": law.stress(problem.ctx, problem.v)}
        self.names = self.components(problem)
        tensor_space = compat.tensor_dg_space(mesh, 0, len(self.names))
        self.stresses = {
            prefix: ([dolfinx.fem.Function(cell_space, name=f"{prefix}_{c}")
                      for c in self.names],
                     forms.lumped_projection(expression, tensor_space, problem.ctx.dx)[1])
            for prefix, expression in stresses.items()}
        self.material_fields = [forms.lumped_projection(f, cell_space, problem.ctx.dx, name)
                                for name, f in problem.material.output_fields().items()]

    @classmethod
    def field_names(cls, problem) -> list[str]:
        """The fields this writer writes for `problem`: only those that exist."""
        components = cls.components(problem)
        names = ["velocity", *(f"stress_{c}" for c in components), "mean_pressure"]
        if problem.plan.needed("viscous"):
            names += [f"viscous_stress_{c}" for c in components]
        return names + list(problem.material.output_fields())

    def write(self, t: float):
        self.velocity.interpolate(self.problem.v)
        functions = [self.velocity]
        for prefix, (components, project) in self.stresses.items():
            values = project().x.array.reshape(-1, len(self.names))
            for i, component in enumerate(components):
                component.x.array[:] = values[:, i]
            functions += components
            if prefix == "stress":
                self.pressure.x.array[:] = -values[:, :3].sum(axis=1) / 3.0
                functions.append(self.pressure)
        functions += [update() for _, update in self.material_fields]
        comm = self.problem.mesh.comm
        with compat.xdmf_file(comm, self.data, "a") as file:
            for function in functions:
                file.write_function(function, t)
        if comm.rank == 0:
            write_combined_xdmf(self.data, self.path)
        comm.Barrier()

    def close(self):
        """Nothing is held open between output times."""


def write_combined_xdmf(source: Path, target: Path) -> None:
    """Rewrite dolfinx's XDMF `source` (a mesh grid, then one temporal collection per
    function) as `target`: one temporal collection whose grid at each time carries the
    mesh and every function's attribute, reading the same HDF5 datasets."""
    import xml.etree.ElementTree as ET
    root = ET.parse(source).getroot()
    domain = root.find("Domain")
    mesh = next(g for g in domain.findall("Grid") if g.get("GridType") == "Uniform")
    relative = os.path.relpath(source.parent, target.parent)

    def rebased(element):
        copy = ET.fromstring(ET.tostring(element))
        for item in copy.iter("DataItem"):
            if item.get("Format") == "HDF" and item.text:
                item.text = f"{relative}/{item.text.strip()}"
        return copy

    times: dict[str, list] = {}
    for collection in domain.findall("Grid"):
        if collection.get("CollectionType") != "Temporal":
            continue
        for grid in collection.findall("Grid"):
            value = grid.find("Time").get("Value")
            times.setdefault(value, []).extend(grid.findall("Attribute"))
    out_root = ET.Element("Xdmf", {"Version": root.get("Version", "3.0")})
    out_domain = ET.SubElement(out_root, "Domain")
    series = ET.SubElement(out_domain, "Grid", {"Name": "fields", "GridType": "Collection",
                                                "CollectionType": "Temporal"})
    for value in sorted(times, key=float):
        grid = ET.SubElement(series, "Grid", {"Name": "fields", "GridType": "Uniform"})
        grid.append(rebased(mesh.find("Topology")))
        grid.append(rebased(mesh.find("Geometry")))
        ET.SubElement(grid, "Time", {"Value": value})
        for attribute in times[value]:
            grid.append(rebased(attribute))
    ET.indent(out_root)
    temporary = target.with_name(target.name + ".tmp")
    ET.ElementTree(out_root).write(temporary, encoding="unicode", xml_declaration=True)
    os.replace(temporary, target)


def reaction_rows(problem, t: float) -> list[dict]:
    """One row per boundary (REACTION_COLUMNS), on every rank. Collective: call inside
    problem.committed_state()."""
    return [{"time": t, "boundary": name, **reaction._asdict()}
            for name, reaction in problem.measures.reactions().items()]


def write_csv(path: Path, columns: list[str], rows: list[dict]) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(v) for k, v in row.items()})


def _fmt(value):
    if isinstance(value, float):
        return f"{value:.10g}"
    return value


def read_csv(path: Path) -> list[dict]:
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        for key, value in row.items():
            try:
                row[key] = float(value)
            except (TypeError, ValueError):
                pass
    return rows


def write_history(directory: Path, output, history: list[dict]) -> None:
    """history.csv, and residuals.csv if the scene asks for it (`output.residuals`)."""
    write_csv(directory / "history.csv", HISTORY_COLUMNS, history)
    if output.residuals:
        write_csv(directory / "residuals.csv", RESIDUAL_COLUMNS, residual_rows(history))


def write_json(path: Path, data: dict) -> None:
    Path(path).write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")

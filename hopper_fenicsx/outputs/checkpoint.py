"""Checkpoints (h5py): the full state of a run, so that `run.py ... --resume` continues a
killed or interrupted run, or extends a finished one, on the same step sequence.

The file holds every field's owned values with the coordinates of their points (nodes,
quadrature points, wall nodes), gathered to rank 0 (Debian's h5py is serial), and the time
loop's and the runner's bookkeeping as JSON. A resume matches its own points to those by
coordinates, so it does not depend on the partition: dolfinx does not partition a mesh the
same way twice, and a run may resume on another number of ranks. The file is written to a
temporary name and renamed, so a kill leaves the previous checkpoint whole.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.model import state

FILE = "checkpoint.h5"
VERSION = 1


# Points are matched by their coordinates on a grid of GRID metres; a point within rounding
# of a grid line is matched on a second grid, shifted by half a cell.
GRID = 1e-8


def _keys(coordinates: np.ndarray, shift: float) -> np.ndarray:
    """One opaque key per point: its grid cell's integer coordinates (2 or 3) as bytes."""
    cells = np.floor(np.asarray(coordinates, dtype=float) / GRID + shift).astype(np.int64)
    width = 8 * cells.shape[1]
    return np.ascontiguousarray(cells).view(np.dtype((np.void, width))).ravel()


def _lookup(table: np.ndarray, coordinates: np.ndarray) -> np.ndarray | None:
    """Row of `table` (all points' coordinates) for each local point; None if one has none."""
    found = np.full(len(coordinates), -1)
    for shift in (0.0, 0.5):
        keys, wanted = _keys(table, shift), _keys(coordinates, shift)
        order = np.argsort(keys, kind="stable")
        position = np.clip(np.searchsorted(keys[order], wanted), 0, len(keys) - 1)
        hit = (keys[order][position] == wanted) & (found < 0)
        found[hit] = order[position[hit]]
    if len(found) and found.min() < 0:
        return None
    return found


def write(directory: Path, problem, loop: dict, extra: dict) -> None:
    """Collective. `loop`: the time loop's state; `extra`: the runner's (rank 0's)."""
    import h5py
    comm = problem.comm
    fields, scalars = state.state(problem)
    owned = {name: (values[:n], coordinates[:n]) for name, (values, coordinates, n)
             in fields.items()}
    gathered = comm.gather(owned, root=0)
    if comm.rank == 0:
        path = Path(directory) / FILE
        temporary = path.with_name(FILE + ".tmp")
        with h5py.File(temporary, "w") as handle:
            handle.attrs["version"] = VERSION
            handle.attrs["ranks"] = comm.size
            meta = {"loop": loop, "extra": extra, "scalars": scalars}
            handle.create_dataset("meta", data=np.frombuffer(
                json.dumps(meta, default=_plain).encode(), dtype=np.uint8))
            for name in fields:
                handle.create_dataset(f"values/{name}", data=np.concatenate(
                    [part[name][0] for part in gathered]))
                handle.create_dataset(f"coordinates/{name}", data=np.concatenate(
                    [part[name][1] for part in gathered]))
        os.replace(temporary, path)
    comm.Barrier()


def read(directory: Path, problem) -> tuple[dict, dict]:
    """Restore `problem`'s state from the checkpoint in `directory`, on any number of ranks;
    returns (loop, extra). Collective; SceneError naming --resume if it does not fit."""
    import h5py
    comm = problem.comm
    payload, error = None, None
    if comm.rank == 0:
        try:
            with h5py.File(Path(directory) / FILE, "r") as handle:
                if int(handle.attrs["version"]) != VERSION:
                    raise SceneError("--resume", f"the checkpoint's format "
                                     f"{handle.attrs['version']} is not {VERSION}")
                meta = json.loads(bytes(handle["meta"][()]).decode())
                tables = {name: (item[()], handle[f"coordinates/{name}"][()])
                          for name, item in _datasets(handle["values"])}
            payload = (meta, tables)
        except SceneError as err:
            error = err
        except (OSError, KeyError, ValueError) as err:
            error = SceneError("--resume", f"the checkpoint in {directory} cannot be read: "
                               f"{' '.join(str(err).split())}")
    error = comm.bcast(error, root=0)
    if error is not None:
        raise error
    meta, tables = comm.bcast(payload, root=0)
    fields, _ = state.state(problem)
    arrays, fits = {}, set(tables) == set(fields)
    for name, (values, coordinates, _) in fields.items():
        if not fits:
            break
        table_values, table_coordinates = tables[name]
        rows = _lookup(table_coordinates, coordinates)
        if rows is None or table_values.shape[1:] != values.shape[1:]:
            fits = False
            break
        arrays[name] = table_values[rows]
    if not comm.allreduce(int(fits), op=_min()):
        raise SceneError("--resume", "the checkpoint was written on another mesh, degree or "
                         "set of boundaries")
    state.restore(problem, arrays, meta["scalars"])
    return meta["loop"], meta["extra"]


def _datasets(group, prefix=""):
    for name, item in group.items():
        if hasattr(item, "shape"):
            yield prefix + name, item
        else:
            yield from _datasets(item, prefix + name + "/")


def _min():
    from mpi4py import MPI
    return MPI.MIN


def _plain(value):
    """NumPy scalars (a wall row's bool, an int64 count) as JSON's own types."""
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not part of a checkpoint")

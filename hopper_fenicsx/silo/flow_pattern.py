"""The flow pattern read off a discharge's committed velocity: mass flow or funnel flow.

Mass flow: the hopper wall slides along its whole length and nothing in the hopper moves
slower than STAGNANT_SHARE (1%) of the outlet's mean speed; else funnel flow, with the
stagnant zone's share of the hopper's volume and its extent. The CORNER share of the wall
next to each end is left out (the singular corners). Collective. The measures and the runs
behind the corner rule: docs/silo-design.md, "The flow pattern's definitions".
"""
from __future__ import annotations

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from hopper_fenicsx.platform import compat
from hopper_fenicsx.scene.geometry import HOPPER_WALL, OUTLET
# The share of the hopper wall's length next to each end that the sliding test leaves out.
from hopper_fenicsx.silo.wall_measures import CORNER, right_side

#: |v| below this share of the outlet's mean speed is at rest.
STAGNANT_SHARE = 0.01
#: A hopper with less than this share of its volume stagnant has no stagnant zone (the
#: outlet's corner cells, the wall's own cells at a stuck node).
NO_ZONE = 1e-3


def flow_pattern(problem, wall_rows: list[dict]) -> dict | None:
    """{"pattern", "outlet_speed", "stagnant_share", "stagnant_y", "wall_sliding_share",
    "wall_stuck_y"} of the committed state; None where the scene has no hopper wall or
    outlet (by role: Scene.boundary_with_role), or no bin-hopper geometry, or nothing flows
    out. `wall_rows`: the stations of the state (one time; rank
    0's, as the run gathers them)."""
    scene = problem.scene
    ctx = problem.ctx
    outlet, hopper_wall = (scene.boundary_with_role(r) for r in (OUTLET, HOPPER_WALL))
    geometry = scene.silo_geometry()
    if outlet not in ctx.boundary_ids or hopper_wall not in ctx.boundary_ids or geometry is None:
        return None
    comm = problem.comm
    rho = scene.material.rho
    outlet_area = ctx.around * comm.allreduce(dolfinx.fem.assemble_scalar(
        dolfinx.fem.form(1.0 * ctx.ds(outlet))), op=MPI.SUM)
    speed_out = problem.measures.mass_flux(outlet) / (rho * outlet_area)
    if not speed_out > 0:
        return None
    threshold = STAGNANT_SHARE * speed_out

    mesh = problem.mesh
    cells = np.arange(mesh.topology.index_map(2).size_local, dtype=np.int32)
    centre = np.array([[1.0 / 3.0, 1.0 / 3.0]])
    speed = compat.eval_expression(dolfinx.fem.Expression(
        ufl.sqrt(ufl.dot(problem.v_n, problem.v_n)), centre), mesh, cells).ravel()
    midpoints = compat.eval_expression(dolfinx.fem.Expression(
        ufl.SpatialCoordinate(mesh), centre), mesh, cells).reshape(-1, 2)
    volume = _cell_volumes(ctx)[:len(cells)]
    hopper = midpoints[:, 1] < geometry.transition_y
    stagnant = hopper & (speed < threshold)
    total = comm.allreduce(float(volume[hopper].sum()), op=MPI.SUM)
    still = comm.allreduce(float(volume[stagnant].sum()), op=MPI.SUM)
    y_low = comm.allreduce(float(midpoints[stagnant, 1].min(initial=np.inf)), op=MPI.MIN)
    y_high = comm.allreduce(float(midpoints[stagnant, 1].max(initial=-np.inf)), op=MPI.MAX)
    stagnant_share = still / total if total > 0 else 0.0

    sliding_share, stuck_y = comm.bcast(
        _wall_sliding(wall_rows, hopper_wall, threshold, geometry.outlet_offset)
        if comm.rank == 0 else None, root=0)
    mass = sliding_share == 1.0 and stagnant_share < NO_ZONE
    return {
        "pattern": "mass flow" if mass else "funnel flow",
        "outlet_speed": speed_out,
        "stagnant_share": stagnant_share,
        "stagnant_y": [y_low, y_high] if still > 0 else None,
        "wall_sliding_share": sliding_share,
        "wall_stuck_y": stuck_y,
        "threshold_share": STAGNANT_SHARE,
        "corner_share": CORNER,
    }


def _cell_volumes(ctx) -> np.ndarray:
    """Each local cell's volume under the scene's measure (r dA in a round silo)."""
    space = compat.scalar_space(ctx.mesh, "DG", 0)
    vec = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(ufl.TestFunction(space) * ctx.dx))
    vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    dofs = compat.cell_dofs(space)[:, 0]
    n = space.dofmap.index_map.size_local
    owned = np.zeros(len(dofs))
    local = dofs < n
    owned[local] = vec.array_r[dofs[local]]
    vec.destroy()
    return owned


def _wall_sliding(wall_rows: list[dict], hopper_wall: str, threshold: float,
                  centre: float = 0.0):
    """(share of the hopper wall's (the boundary `hopper_wall`'s) length that slides,
    [y_low, y_high] of its stations that do not, or None). Each side of a full model (parted
    at the outlet's centre x = `centre`) is its own wall line."""
    total, sliding, stuck = 0.0, 0.0, []
    for right in (False, True):
        wall = sorted((r for r in wall_rows if r["wall"] == hopper_wall
                       and right_side(r, centre) == right), key=lambda r: r["s"])
        if not wall:
            continue
        ends = float(wall[0]["s"]), float(wall[-1]["s"])
        margin = CORNER * (ends[1] - ends[0])
        wall = [r for r in wall if ends[0] + margin < float(r["s"]) < ends[1] - margin]
        if not wall:
            continue
        length = _station_lengths(np.array([float(r["s"]) for r in wall]))
        slides = np.array([abs(float(r["v_t"])) >= threshold for r in wall])
        total += float(length.sum())
        sliding += float(length[slides].sum())
        stuck += [float(r["y"]) for r, moving in zip(wall, slides) if not moving]
    share = sliding / total if total > 0 else 0.0
    return share, ([min(stuck), max(stuck)] if stuck else None)


def _station_lengths(s: np.ndarray) -> np.ndarray:
    """The length of wall each station stands for: half the gaps to its neighbours."""
    if len(s) < 2:
        return np.ones(len(s))
    edges = np.concatenate([[s[0]], 0.5 * (s[1:] + s[:-1]), [s[-1]]])
    return np.diff(edges)

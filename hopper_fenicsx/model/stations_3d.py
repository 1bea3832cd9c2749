"""The wall stations of a 3-D scene (wall_pressure.csv): per wall node its coordinates, its
angle around the vertical axis, its depth below the wall's top, its nodal values and their
facet means, gathered to rank 0.

The plane sections' stations (`measures.WallStations`) walk each wall as a chain of
segments with an arc length; a 3-D wall is a surface, so a station is placed by its height
and its angle around the z axis instead, and its facet mean is the area-weighted mean over
the triangles it lies on of each triangle's mean, taken with the rule that integrates a
P_k field on the triangle exactly (P1: its vertices; P2: its mid-side nodes, the vertices
weighing 0). As in 2-D, the facet means carry no share of the nodal mode between vertices
and mid-sides that has no resultant.
"""
from __future__ import annotations

import dolfinx.fem
import numpy as np

from hopper_fenicsx.model.forms import LUMPED_TRIANGLE_RULES

# Columns of a station's row besides "time" and "wall" (outputs.io.WALL_COLUMNS_3D).
_NODAL = ("x", "y", "z", "p_n", "tau", "v_n", "v_t", "slip")


def _rounded(points: np.ndarray, scale: float) -> list:
    """Hashable keys of points, equal for points equal to rounding (1e-9 of the scale)."""
    return [tuple(p) for p in np.round(points / (1e-9 * scale)).astype(np.int64)]


def facet_rule(points: np.ndarray, lumped: bool = False) -> np.ndarray:
    """The weights (summing to 1) of a triangle's nodes, `points` (3 or 6, 3): the rule
    whose points are the P_k nodes and which integrates P_k exactly. A node that is the
    midpoint of two others is a mid-side node (1/3 each on P2, its vertices 0). `lumped`:
    a curved wall's rule, forms.LUMPED_TRIANGLE_RULES."""
    if len(points) == 3:
        return np.full(3, 1.0 / 3.0)
    scale = np.ptp(points, axis=0).max()
    mids = np.zeros(len(points), bool)
    for i in range(len(points)):
        for j in range(i + 1, len(points)):
            gap = np.linalg.norm(points - 0.5 * (points[i] + points[j]), axis=1)
            mids |= gap < 1e-9 * scale
    if mids.sum() != 3:
        raise ValueError(f"a P2 triangle has 3 mid-side nodes, found {int(mids.sum())}")
    if lumped:
        weights = 2.0 * np.array(LUMPED_TRIANGLE_RULES[2][1])
        return np.where(mids, weights[3], weights[0])
    return np.where(mids, 1.0 / 3.0, 0.0)


def _triangle_area(points: np.ndarray, weights: np.ndarray) -> float:
    corners = points[weights == weights.min()] if len(points) == 6 else points
    return 0.5 * float(np.linalg.norm(np.cross(corners[1] - corners[0],
                                               corners[2] - corners[0])))


class WallStations3D:
    """Wall pressures at the wall nodes of a 3-D scene, gathered to rank 0."""

    def __init__(self, problem):
        self.problem = problem
        self.comm = problem.comm
        self.facets = {w.name: self._gather_facets(w) for w in problem.walls}

    def _gather_facets(self, wall):
        """Per owned facet of the wall: its nodes' coordinates, rule weights and area."""
        ctx = self.problem.ctx
        tags, fdim = ctx.facet_tags, ctx.mesh.topology.dim - 1
        owned = ctx.mesh.topology.index_map(fdim).size_local
        facets = tags.indices[(tags.values == ctx.boundary_ids[wall.name]) & (tags.indices < owned)]
        coords = ctx.V.tabulate_dof_coordinates()
        rows = []
        for facet in facets:
            # remote=False: the facet is owned here, and the call must not be collective.
            points = coords[dolfinx.fem.locate_dofs_topological(ctx.V, fdim, np.array([facet]),
                                                                remote=False)]
            weights = facet_rule(points, lumped=wall.curved)
            rows.append((points, weights, _triangle_area(points, weights)))
        gathered = self.comm.gather(rows, root=0)
        return [row for part in gathered for row in part] if self.comm.rank == 0 else None

    def rows(self, t: float) -> list[dict]:
        """One dict per wall station, on rank 0 (empty elsewhere)."""
        out = []
        for wall in self.problem.walls:
            values = wall.station_values()
            local = np.column_stack([values[k].astype(float) for k in _NODAL])
            gathered = self.comm.gather(local, root=0)
            if self.comm.rank != 0:
                continue
            table = np.vstack(gathered)
            facet = self._facet_means(table[:, :3], table[:, 3:5], self.facets[wall.name])
            depth = table[:, 2].max(initial=0.0) - table[:, 2]
            angle = np.degrees(np.arctan2(table[:, 1], table[:, 0])) % 360.0
            for i in np.lexsort((angle, depth)):
                row = dict(zip(_NODAL, table[i]))
                row["slip"] = int(row["slip"])
                out.append({"time": t, "wall": wall.name, **row, "theta": angle[i],
                            "s": depth[i], "p_n_facet": facet[i, 0], "tau_facet": facet[i, 1]})
        return out

    @staticmethod
    def _facet_means(points: np.ndarray, values: np.ndarray, facets: list) -> np.ndarray:
        """Per station, the area-weighted mean of its triangles' means of `values`."""
        scale = np.ptp(points, axis=0).max() if len(points) else 1.0
        index = {key: i for i, key in enumerate(_rounded(points, scale))}
        total = np.zeros_like(values)
        area = np.zeros(len(points))
        for nodes, weights, facet_area in facets:
            # The stations are the nodes the rule weighs (walls.SlipWall.station_values).
            pairs = [(index[key], w) for key, w in zip(_rounded(nodes, scale), weights)
                     if key in index and w > 0]
            members = [i for i, _ in pairs]
            mean = np.array([w for _, w in pairs]) @ values[members] / sum(w for _, w in pairs)
            total[members] += facet_area * mean
            area[members] += facet_area
        return total / np.maximum(area, 1e-300)[:, None]


def wall_stations(problem):
    """The wall stations of `problem`'s dimension: a section's chains, or 3-D surfaces."""
    if problem.mesh.geometry.dim == 3:
        return WallStations3D(problem)
    from hopper_fenicsx.model.measures import WallStations
    return WallStations(problem)

"""A Problem's committed state: what a step leaves to the next (velocity, stress history,
the material's and the walls' histories, two scalars). `state` and `restore` are what a
checkpoint (`outputs.checkpoint`) saves and loads; `load_state` hands one scene's end
state to the next scene's problem in memory (`initial.from_scene`), and
`apply_initial_velocity` sets the scene's own initial velocity.
"""
from __future__ import annotations

import weakref

import dolfinx.fem
import numpy as np
import ufl

from hopper_fenicsx.errors import SceneError
from hopper_fenicsx.platform import compat

# problem -> its stress points' coordinates (computed once: the Expression's compilation
# is collective)
_POINTS = weakref.WeakKeyDictionary()


def load_state(problem, other) -> None:
    """Start `problem` at rest from `other`'s committed state (built on the same mesh
    object): its stress history, wall histories (normal gap, friction), plastic strain."""
    if other.mesh is not problem.mesh:
        raise ValueError("load_state needs both problems on one mesh object")
    problem.stress_n.x.array[:] = other.stress_n.x.array
    problem.v.x.array[:] = 0.0
    problem.v_n.x.array[:] = 0.0
    problem.cfl_per_second = 0.0
    problem.dt_previous = 0.0  # a scene starts with one level (model.time_scheme)
    problem.material.load_state(other.material)
    theirs = {b.name: b for b in other.boundaries}
    for boundary in problem.boundaries:
        # A wall takes what it shares with theirs: a slip wall (a friction wall pruned
        # at mu_w = 0) a friction wall's normal gap, and the other way round.
        other_kind = type(theirs.get(boundary.name))
        if isinstance(boundary, other_kind) or issubclass(other_kind, type(boundary)):
            boundary.load_state(theirs[boundary.name].state())


def state(problem) -> tuple[dict, dict]:
    """Everything a committed step leaves behind, for a checkpoint: (name -> (values,
    coordinates, owned) with one row of values per point of this rank, ghosts included,
    the points' coordinates, and how many leading rows it owns; the scalars). Keyed by
    coordinates, a checkpoint does not depend on the partition."""
    V, Q = problem.ctx.V, problem.ctx.Q
    gdim = problem.mesh.geometry.dim
    nodes = V.tabulate_dof_coordinates()[:, :gdim]
    owned_nodes = V.dofmap.index_map.size_local
    points = quadrature_point_coordinates(problem)
    owned_points = Q.dofmap.index_map.size_local

    def on_nodes(values):
        return (np.array(values).reshape(len(nodes), -1), nodes, owned_nodes)

    def on_points(values):
        return (np.array(values).reshape(len(points), -1), points, owned_points)

    out = {"v_n": on_nodes(problem.v_n.x.array),
           "stress_n": on_points(problem.stress_n.x.array)}
    for name, function in problem.material.output_fields().items():
        out[f"material/{name}"] = on_points(function.x.array)
    for boundary in problem.boundaries:  # a wall's history (walls.SlipWall.checkpoint_rows)
        for name, values in boundary.state().items():
            out[f"boundary/{boundary.name}/{name}"] = boundary.checkpoint_rows(
                np.array(values), nodes)
    owners = {id(level.committed): b for b in problem.boundaries for level in b.levels()}
    for level in problem.levels:  # a two-level scheme's x^(n-1) (model.time_scheme)
        if level.previous is None:
            continue
        values = level.previous.x.array
        if level.committed.function_space is Q:
            out[f"previous/{level.name}"] = on_points(values)
        elif id(level.committed) in owners:
            out[f"previous/{level.name}"] = owners[id(level.committed)].checkpoint_rows(
                np.array(values), nodes)
        else:
            out[f"previous/{level.name}"] = on_nodes(values)
    scalars = {"load_rate": problem.load_rate, "cfl_per_second": problem.cfl_per_second,
               "pruned": int(problem.plan.prune), "dt_previous": problem.dt_previous}
    return out, scalars


def quadrature_point_coordinates(problem) -> np.ndarray:
    """(x, y), or (x, y, z) in 3-D, of this rank's quadrature points (ghost cells' included), in Q's order
    (computed once per problem: the Expression's compilation is collective)."""
    if problem not in _POINTS:
        expression = dolfinx.fem.Expression(ufl.SpatialCoordinate(problem.mesh),
                                            problem.material.points)
        _POINTS[problem] = compat.quadrature_values(
            expression, problem.material.scalar_space, components=problem.mesh.geometry.dim)
    return _POINTS[problem]


def restore(problem, arrays: dict, scalars: dict) -> None:
    """The inverse of state(): `arrays` holds every local row (ghosts included). A
    state of the other pruning (--no-prune) holds other fields: refused."""
    if bool(scalars.get("pruned", 1)) != problem.plan.prune:
        made = "without" if scalars.get("pruned", 1) else "with"
        raise SceneError("--no-prune", f"the checkpoint was made {made} --no-prune: "
                         "resume it the same way")

    def flat(name):
        return np.asarray(arrays[name]).ravel()
    problem.v_n.x.array[:] = flat("v_n")
    problem.v.x.array[:] = flat("v_n")
    problem.stress_n.x.array[:] = flat("stress_n")
    for name, function in problem.material.output_fields().items():
        function.x.array[:] = flat(f"material/{name}")
    for boundary in problem.boundaries:
        prefix = f"boundary/{boundary.name}/"
        values_of = {k[len(prefix):]: np.asarray(v) for k, v in arrays.items()
                     if k.startswith(prefix)}
        for key, values in values_of.items():
            values_of[key] = values.ravel() if values.ndim > 1 and values.shape[1] > 1 \
                else values.reshape(-1)
        if values_of:
            boundary.load_state(values_of)
    for level in problem.levels:
        if level.previous is not None:
            level.previous.x.array[:] = flat(f"previous/{level.name}")
    problem.load_rate = float(scalars["load_rate"])
    problem.cfl_per_second = float(scalars["cfl_per_second"])
    problem.dt_previous = float(scalars.get("dt_previous", 0.0))


def apply_initial_velocity(problem) -> None:
    """v = v^n = `initial.velocity` at t = 0; nothing if it is empty (at rest). Called
    after load_state, it replaces the preceding scene's rest velocity. Collective: a
    component that is not finite at some node is a SceneError on every rank."""
    components = problem.scene.initial.velocity_expressions()
    if not components:
        return
    X = problem.ctx.V.tabulate_dof_coordinates()
    error = None
    try:
        for component in components:
            component.check_finite("initial.velocity", x=X[:, 0], y=X[:, 1])
    except SceneError as err:
        error = err
    errors = [e for e in problem.comm.allgather(error) if e is not None]
    if errors:
        raise errors[0]
    problem.v_n.interpolate(lambda X: np.vstack([c.numpy(x=X[0], y=X[1])
                                                 for c in components]))
    problem.v_n.x.scatter_forward()
    problem.v.x.array[:] = problem.v_n.x.array
    problem.v.x.scatter_forward()
    problem.cfl_per_second = problem.measure_cfl_per_second()  # the first step's dt cap

"""What every boundary kind is (`Boundary`: its terms, conditions, history and traction)
and the facet and node lookups the kinds share. The kinds are `model.boundaries` (supports,
tractions) and `model.walls` (slip and friction walls)."""
from __future__ import annotations

import dolfinx.fem
import numpy as np
import ufl

from hopper_fenicsx.model.forms import FormContext


def _facets(ctx: FormContext, name: str) -> np.ndarray:
    tags = ctx.facet_tags
    return tags.indices[tags.values == ctx.boundary_ids[name]]


def _facet_dim(ctx: FormContext) -> int:
    return ctx.mesh.topology.dim - 1


def _gdim(ctx: FormContext) -> int:
    """Components of a vector at a node: 2 in a plane or axisymmetric section, 3 in 3-D."""
    return ctx.mesh.geometry.dim


def _boundary_dofs(ctx: FormContext, name: str) -> np.ndarray:
    """Block (node) indices of V on the named boundary, owned and ghost."""
    return dolfinx.fem.locate_dofs_topological(ctx.V, _facet_dim(ctx), _facets(ctx, name))


class Boundary:
    """A named part of the boundary. The base contributes nothing (traction-free)."""

    reports_wall_pressure = False

    def __init__(self, name: str, spec, ctx: FormContext):
        self.name, self.spec, self.ctx = name, spec, ctx

    def terms(self) -> dict:
        return {}

    def preconditioner_terms(self) -> dict:
        """The terms whose derivative is the multigrid's preconditioning matrix (only
        `solver.linear = "amg"` asks): the terms themselves unless a kind's derivative would
        make that matrix indefinite."""
        return self.terms()

    def dirichlet(self) -> list:
        return []

    def update(self, t: float) -> None:
        """Set time-dependent data for the step ending at t."""

    def commit(self) -> None:
        """Take the converged step's boundary state as history."""

    def state(self) -> dict:
        """The history this boundary carries between steps (arrays, by name)."""
        return {}

    def levels(self) -> list:
        """Its histories' time levels (model.time_scheme.Levels), for the scheme."""
        return []

    def load_state(self, state: dict) -> None:
        """Start from `state` (another run's boundary of the same kind on the same mesh)."""

    def traction(self):
        """The traction (UFL vector) this boundary exerts on the material, if it has one."""
        return None

    def traction_form(self, direction):
        """The integral of the traction along the UFL vector `direction`, with the rule
        (or rules) the residual integrates it with; None without a traction."""
        traction = self.traction()
        return None if traction is None else ufl.dot(traction, direction) * self.ctx.ds(
            self.name)

    def owned_nodes(self) -> np.ndarray:
        """Block (node) indices of V on this boundary that this rank owns."""
        dofs = _boundary_dofs(self.ctx, self.name)
        return dofs[dofs < self.ctx.V.dofmap.index_map.size_local]

"""What a built Problem assembles and stores, counted over all ranks: its named terms, the
size of its residual and Jacobian integrands, the values its functions hold. `run.py
--explain` prints it; `tests/test_pruning.py` compares a pruned problem with a kept one.
"""
from __future__ import annotations

import dolfinx.fem

from hopper_fenicsx.model import forms


def held_functions(problem) -> dict:
    """Every dolfinx Function the problem holds (its own, its material's, boundaries',
    stress transport's and time levels'), by owner and attribute: what the run stores."""
    owners = {"problem": problem, "material": problem.material,
              "convection": problem.convection,
              **{f"boundary {b.name}": b for b in problem.boundaries},
              # A two-level scheme's x^(n-1) and base (model.time_scheme); one level: none.
              **{f"level {level.name}": level for level in problem.levels}}
    held, seen = {}, set()
    for owner, obj in owners.items():
        for attribute, value in (vars(obj).items() if obj is not None else ()):
            # Each once: the stress transport's velocity is v^n itself.
            if isinstance(value, dolfinx.fem.Function) and id(value) not in seen:
                seen.add(id(value))
                held[f"{owner}.{attribute}"] = value
    return held


def footprint(problem) -> dict:
    """The problem's named terms, the size of its residual and Jacobian integrands (UFL
    nodes: the work per quadrature point the kernels do), the values its functions hold,
    and whether it runs a return map."""
    from ufl.algorithms import expand_derivatives
    from ufl.corealg.traversal import unique_pre_traversal

    def nodes(form):
        return sum(len(list(unique_pre_traversal(i.integrand()))) for i in form.integrals())
    residual = forms.residual(problem.terms)
    stored = 0
    for function in held_functions(problem).values():
        index_map = function.function_space.dofmap.index_map
        stored += index_map.size_global * function.function_space.dofmap.index_map_bs
    return {"terms": len(problem.terms), "residual_nodes": nodes(residual),
            "jacobian_nodes": nodes(expand_derivatives(
                problem.jacobian(residual, preconditioner=True))),
            "stored_values": stored, "return_map": problem.material.needs_return_map,
            "stress_transport": problem.convection is not None}

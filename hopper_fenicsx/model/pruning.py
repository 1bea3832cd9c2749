"""What a scene leaves out: one decision per piece of the model, each with its reason.

A piece is needed when the scene's coefficient for it is not zero (or the model has it at
all). A piece that is not needed is left out whole: its terms are neither compiled nor
assembled, its fields never allocated, its point work never done. With `prune=False`
(`run.py --no-prune`) every piece is kept with the scene's coefficient, zero where the scene
says zero, so that a run can be set against its pruned self: the two agree to rounding
(tests/test_pruning.py), and the difference in run time is what the pruning saves.

This module decides; `forms`, `boundaries` and `problem` build what it keeps, and
`explain` prints the decisions. It reads only the scene.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from hopper_fenicsx.materials import interface as materials
from hopper_fenicsx.scene import boundary_kinds as scene_mod
from hopper_fenicsx.scene.expressions import constant_or_parse

# An elastic material kept in (prune=False) runs as Mohr-Coulomb with this cohesion: a yield
# surface no stress of a silo reaches (the return map then is the identity, exactly).
UNREACHABLE_COHESION = 1e14  # the largest cohesion a scene takes (scene.checks.RANGES)


@dataclass(frozen=True)
class Piece:
    name: str  # "viscous", "friction:bin_wall", ...
    what: str  # what it consists of: terms, fields, work
    needed: bool
    reason: str  # why it is needed, or why not (the scene's field that decides)


@dataclass(frozen=True)
class Plan:
    pieces: tuple
    prune: bool = True
    _names: dict = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "_names", {p.name: p for p in self.pieces})

    def piece(self, name: str) -> Piece:
        return self._names[name]

    def needed(self, name: str) -> bool:
        return self._names[name].needed

    def keeps(self, name: str) -> bool:
        """Whether the piece is built: needed, or everything is kept (prune=False)."""
        return self._names[name].needed or not self.prune

    def left_out(self) -> list[Piece]:
        return [p for p in self.pieces if not self.keeps(p.name)]

    def kept_at_zero(self) -> list[Piece]:
        """Pieces built although not needed (prune=False): they carry a zero coefficient."""
        return [p for p in self.pieces if self.keeps(p.name) and not p.needed]


def step_viscosity_reason(scene) -> tuple[bool, str]:
    """(whether a step needs the step viscosity, why): only a rate-independent step of
    non-associated Mohr-Coulomb, which loses ellipticity at first yield (forms.bulk_terms)."""
    material = scene.material
    if not materials.material_class(material.model).needs_return_map:
        return False, f"material.model = {material.model}: no yield, the step is well posed"
    if material.psi >= material.phi:
        return False, "psi = phi: associated flow, the step is well posed"
    solver = scene.solver
    if scene.loading.quasi_static:
        if solver.step_viscosity > 0:
            return True, (f"quasi-static non-associated Mohr-Coulomb: a dashpot of "
                          f"{solver.step_viscosity:g} E dt on the step's change of velocity")
        return False, "solver.step_viscosity = 0"
    if solver.dynamic_step_viscosity == 0:
        return False, "solver.dynamic_step_viscosity = 0"
    # Retries only shorten the step, so the scene's dt decides.
    floor = solver.dynamic_step_viscosity * material.E * scene.time.dt
    least = materials.rate_law_for(material).floor_viscosity
    if material.viscous == "newtonian":
        what = f"material.viscosity = {material.viscosity:g} Pa s"
    else:  # a rate law whose viscosity varies: its least one (its floor)
        what = f"the {material.viscous} law's floor viscosity {least:.4g} Pa s"
    if floor > least * (1 + 1e-9):
        return True, (f"{what} is below "
                      f"{solver.dynamic_step_viscosity:g} E dt = {floor:.4g} Pa s")
    return False, (f"{what} >= "
                   f"{solver.dynamic_step_viscosity:g} E dt = {floor:.4g} Pa s")


def traction_is_free(spec) -> bool:
    """A traction boundary whose pressure and vector are the constant 0."""
    values = [spec.pressure, *spec.vector]
    expressions = [constant_or_parse(v, ("t", "x", "y"), "traction") for v in values]
    return all(e.is_constant and e.value() == 0.0 for e in expressions)


def plan(scene, prune: bool = True) -> Plan:
    """The pieces of `scene`'s model and which of them it needs."""
    material, loading = scene.material, scene.loading
    dynamic = not loading.quasi_static
    static_reason = "loading.quasi_static = true"
    law = materials.rate_law_for(material)
    pieces = [
        Piece("plasticity", "the Mohr-Coulomb return map and consistent tangent at every "
              "stress point; the trial stress, tangent, plastic strain and yielded fields",
              *materials.material_class(material.model).pruning(material)),
        Piece("viscous", law.what, law.active, law.reason),
        Piece("inertia", "the inertia and momentum-convection terms; the kinetic energy "
              "and the CFL number in history.csv", dynamic,
              "loading.quasi_static = false" if dynamic else static_reason),
        Piece("stress_transport", "the upwind convection and the Jaumann rotation of the "
              "stress history at each step's start (a spin gradient at every stress point)",
              dynamic, "an Eulerian (dynamic) scene" if dynamic else
              f"{static_reason}: a small-displacement, Lagrangian step"),
        Piece("gravity", "the body-force term", loading.gravity > 0,
              f"loading.gravity = {loading.gravity:g} m/s2"),
        Piece("step_viscosity", "the step-viscosity term (a dashpot on the step's change "
              "of velocity)", *step_viscosity_reason(scene)),
    ]
    for name, spec in scene.boundaries.items():
        if isinstance(spec, scene_mod.Friction):
            pieces.append(Piece(
                f"friction:{name}", f"the Coulomb friction term on {name} and its history "
                "(the friction traction and the tie branch at its nodes)", spec.mu_w > 0,
                f"boundaries.{name}.mu_w = {spec.mu_w:g}" + ("" if spec.mu_w > 0 else
                                                              ": a slip wall")))
        if isinstance(spec, scene_mod.Traction):
            free = traction_is_free(spec)
            pieces.append(Piece(f"traction:{name}", f"the traction term on {name}", not free,
                                f"boundaries.{name}: traction-free" if free else
                                f"boundaries.{name}: a load"))
    return Plan(tuple(pieces), prune)

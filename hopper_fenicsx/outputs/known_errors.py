"""The errors a work-precision study measured, for runs of the scene it studied: a run whose
mesh size, degree or step was in the study's grid states the study's spatial and temporal
error for it in summary.json (`study_errors`).

A study's findings are stored as `hopper_fenicsx/data/known_errors/<scene>.json` (written by
`run.py study work-precision` as `known_errors.json`, copied there by hand after a full
study). A run matches when its scene equals the studied one in everything but the study's
knobs and the run's length and output (`fingerprint`): another material, wall or geometry is
another scene, whose error the study does not know.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

KNOWN = Path(__file__).resolve().parents[1] / "data" / "known_errors"
# What may differ between a run and the studied scene: the study's knobs, the run's length
# and its output, the text, and the solver's path to the same answer (the line search:
# bt and cp agree to 2e-9 of the largest wall pressure, below the study's noise floor; the
# tolerances and when the Jacobian is refreshed, whose differences stay below 1e-3 of the
# largest after 2 s, docs/performance.md).
IGNORED = {"name": None, "description": None, "output": None,
           "geometry": ("mesh_size",),
           "solver": ("degree", "rtol", "atol", "jacobian", "refresh_ratio", "linear",
                      "line_search", "max_iterations", "stall_iterations", "creep_iterations"),
           "time": ("dt", "t_end", "error_estimate", "scheme")}
MEASURES = ("segment_normal", "profile")
# Stated where the study measured them: the same without the bin-hopper transition's
# segments (whose pressures do not converge), and those segments on their own.
PARTS = ("segment_normal_away", "profile_away", "transition")
# Keys the scene language gained after the stored studies ran, left out of the fingerprint
# at the value that is the scene those studies ran (section, key) -> value.
NEUTRAL = {("material", "viscous"): "newtonian", ("material", "viscous_parameters"): {},
           ("geometry", "outlet_offset"): 0.0,
           ("solver", "volumetric"): "full", ("solver", "stick_penalty"): "auto"}
# The time integrator of each temporal family (the time scheme is a study knob).
SCHEMES = {"dt": None, "bdf2": "bdf2"}


def fingerprint(scene) -> str:
    data = scene.to_dict()
    for (section, key), value in NEUTRAL.items():
        if data.get(section, {}).get(key) == value:
            data[section].pop(key)
    for section, keys in IGNORED.items():
        if keys is None:
            data.pop(section, None)
        else:
            for key in keys:
                data.get(section, {}).pop(key, None)
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def build(scene, rows: list[dict], window: str, best) -> dict:
    """known_errors.json from a study's rows (study.csv) of `scene`: per mesh size and
    degree the spatial error at the study's base dt (families h and P1), per dt the temporal
    error on the base mesh; `best(row, measure)`: the row's error (Richardson's where the
    family has one)."""
    out = {"scene": scene.name, "fingerprint": fingerprint(scene), "window": window,
           "spatial": [], "temporal": []}
    for r in rows:
        if not int(r["completed"]):
            continue
        values = {m: best(r, m) for m in MEASURES}
        if not all(math.isfinite(v) for v in values.values()):
            continue
        if int(r["reference"]) and not any(values.values()):
            continue  # measured against itself: its error is not known
        values.update({m: best(r, m) for m in PARTS if math.isfinite(best(r, m))})
        if r["family"] in ("h", "P1"):
            out["spatial"].append({"mesh_size": r["mesh_size"], "degree": int(r["degree"]),
                                   "at_dt": r["dt"], **values})
        elif r["family"] in SCHEMES:
            scheme = SCHEMES[r["family"]] or scene.time.scheme
            out["temporal"].append({"dt": r["dt"], "on_mesh_size": r["mesh_size"],
                                    "scheme": scheme, **values})
    return out


def lookup(scene, directory: Path = KNOWN) -> dict | None:
    """The study's errors for this run's mesh size and degree and for its dt, if a stored
    study is of this scene; None otherwise."""
    if not directory.is_dir():
        return None
    key = fingerprint(scene)
    for path in sorted(directory.glob("*.json")):
        known = json.loads(path.read_text())
        if known.get("fingerprint") != key:
            continue
        h, degree, dt = scene.geometry.mesh_size, scene.solver.degree, scene.time.dt
        spatial = next((e for e in known["spatial"] if math.isclose(e["mesh_size"], h)
                        and e["degree"] == degree), None)
        scheme = scene.time.scheme  # a study before the knob ran backward Euler only
        temporal = next((e for e in known["temporal"] if math.isclose(e["dt"], dt)
                         and e.get("scheme", "backward_euler") == scheme), None)
        if spatial is None and temporal is None:
            return None
        return {"study": known["window"], "spatial": spatial, "temporal": temporal}
    return None

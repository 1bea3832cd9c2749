"""hopper-fenicsx: viscous-plastic granular flow in a bin-hopper with FEniCSx.

The Python API: `load_scene` (a built-in name or a TOML file, with overrides), `Scene`
(frozen dataclasses, `Scene.replace`), `run_scene` (writes the output contract and returns
the summary and the wall stations).
"""
from hopper_fenicsx.errors import SceneError, SolverError
from hopper_fenicsx.scene.spec import Scene, load_scene, scene_from_dict


def run_scene(*args, **kwargs):
    # dolfinx is imported only when a run starts
    from hopper_fenicsx.run.runner import run_scene as _run
    return _run(*args, **kwargs)


__all__ = ["Scene", "SceneError", "SolverError", "load_scene", "scene_from_dict", "run_scene"]

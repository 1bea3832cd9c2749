"""--resume: the scene to go on with must be the checkpoint's, but for its end time and
its output settings (which may grow: a finished run extended to a later t_end)."""
from __future__ import annotations

from pathlib import Path

from hopper_fenicsx.errors import SceneError


def _flat(data: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out




def check_resumable(scene, directory: Path) -> None:
    """The scene to resume must be the checkpoint's, up to its end time and its output
    settings (which may grow: a finished run extended to a later t_end)."""
    import tomllib
    try:
        stored = tomllib.loads((directory / "scene.toml").read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise SceneError("--resume", f"{directory} holds no readable scene.toml: "
                         f"{' '.join(str(err).split())}") from None
    free = ("time.t_end", "output.")
    ours, theirs = (_flat(d) for d in (tomllib.loads(scene.to_toml()), stored))
    differ = sorted(k for k in set(ours) | set(theirs)
                    if ours.get(k) != theirs.get(k) and not k.startswith(free))
    if differ:
        raise SceneError("--resume", f"the scene differs from the checkpoint's in "
                         f"{', '.join(differ)} (only time.t_end and [output] may change)")

"""The generated docs: docs/scenes.md is the scene reference made from the scene dataclasses
(hopper_fenicsx/scene/reference.py), docs/layout.md the module map made from the modules'
docstrings (docs/make_layout.py): each must equal its generator's output."""
import dataclasses
from pathlib import Path

from hopper_fenicsx.scene import reference

DOC = Path(__file__).resolve().parents[1] / "docs" / "scenes.md"


def test_scenes_md_is_the_generators_output():
    assert DOC.exists(), f"docs/scenes.md is missing; make it with: {reference.COMMAND}"
    assert DOC.read_text(encoding="utf-8") == reference.render(), (
        f"docs/scenes.md is out of date with the scene dataclasses; regenerate it with: "
        f"{reference.COMMAND}")


def test_every_scene_field_has_a_meaning_and_a_range():
    assert reference.missing_docs() == [], (
        "scene fields without FIELD_DOC (allowed values, meaning) next to their dataclass: "
        + ", ".join(reference.missing_docs()))


def test_every_key_of_a_scene_file_is_in_the_reference():
    text = DOC.read_text(encoding="utf-8")
    for cls in reference.documented_classes():
        for f in dataclasses.fields(cls):
            if f.name in ("kind", "base_dir") or cls is reference.spec.Scene and \
                    f.name not in reference.TOP_LEVEL:
                continue  # kind heads its section; base_dir is not a key; tables are sections
            assert f"| `{f.name}` |" in text, f"{cls.__name__}.{f.name} is not in docs/scenes.md"


def test_layout_md_is_the_module_map():
    """docs/layout.md is made from the modules' docstrings: a module added, moved or
    renamed without it fails here."""
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    made = subprocess.run([sys.executable, str(root / "docs" / "make_layout.py")],
                          capture_output=True, text=True, check=True).stdout
    assert (root / "docs" / "layout.md").read_text() == made, (
        "docs/layout.md is stale: /usr/bin/python3 docs/make_layout.py > docs/layout.md")

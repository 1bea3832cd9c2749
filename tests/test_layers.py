"""The package's layers import downwards only: a module may import its own layer and the
layers below it, never one above (no cycles between folders, hidden in a function or not).
The Python API (`hopper_fenicsx/__init__.py`) sits on top and is not a layer."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "hopper_fenicsx"
# lowest first; a layer may import any layer at or before its own position
LAYERS = ["errors", "platform", "materials", "scene", "mesh", "model", "numerics", "silo",
          "outputs", "run", "studies", "cli"]
SAME = {"errors": 0, "platform": 0}  # one bottom layer


def _layer(module: str) -> int:
    part = module.split(".")[1]
    return SAME.get(part, LAYERS.index(part))


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "hopper_fenicsx":
                names = [a.name for a in node.names]
                yield node.lineno, [f"hopper_fenicsx.{n}" for n in names
                                    if (PACKAGE / n).is_dir() or (PACKAGE / f"{n}.py").exists()]
            elif node.module.startswith("hopper_fenicsx."):
                yield node.lineno, [node.module]
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            yield node.lineno, ["relative"]
        elif isinstance(node, ast.Import):
            yield node.lineno, [a.name for a in node.names if a.name.startswith("hopper_fenicsx.")]


def test_every_module_sits_in_a_layer():
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        if rel.as_posix() == "__init__.py":
            continue
        assert rel.parts[0].removesuffix(".py") in LAYERS, f"{rel} is in no layer"


def test_imports_run_downwards():
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.as_posix() == "__init__.py":
            continue
        here = _layer("hopper_fenicsx." + rel.parts[0].removesuffix(".py"))
        for line, targets in _imports(path):
            for target in targets:
                assert target != "relative", f"{rel}:{line}: a relative import (use absolute)"
                if _layer(target) > here:
                    upward.append(f"{rel}:{line} imports {target}")
    assert not upward, "imports against the layers:\n" + "\n".join(upward)

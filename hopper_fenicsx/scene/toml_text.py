"""TOML text of a resolved scene (scene.toml): strings and keys escaped as TOML needs, so
that --resume reads back what a run wrote."""
from __future__ import annotations

import json

from hopper_fenicsx.errors import key_field


# --- writing ------------------------------------------------------------------------------
def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if value is None:
        raise TypeError("TOML has no null")
    raise TypeError(f"cannot write {value!r} as TOML")


def _toml_string(text: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's (control characters as \\uXXXX), but
    for DEL, which TOML also refuses raw."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_key(key: str) -> str:
    return key_field("", key).replace("\x7f", "\\u007f")


def dump_toml(data: dict, prefix: str = "") -> str:
    """Minimal TOML writer for nested tables of scalars and lists (what scenes hold)."""
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        elif value is not None:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    out = "\n".join(lines)
    for key, table in tables:
        name = f"{prefix}{_toml_key(key)}"
        body = dump_toml(table, prefix=f"{name}.") if table else ""  # e.g. no mesh.parameters
        has_scalars = any(not isinstance(v, dict) for v in table.values())
        header = f"[{name}]\n" if has_scalars or not table else ""
        out += ("\n\n" if out else "") + header + body
    return out.strip() + "\n"

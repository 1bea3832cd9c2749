"""Errors a user can act on: each names the scene field (or the step) at fault."""
import json
import re

# Where str.splitlines breaks a line: none of these may reach a one-line message.
_LINE_BREAKS = re.compile("[\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029]")
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _one_line(text: str) -> str:
    return _LINE_BREAKS.sub(lambda m: json.dumps(m.group())[1:-1], text)


def key_field(prefix: str, key) -> str:
    """The dotted field of `key` inside `prefix` ('' at the top), the key written as TOML
    writes it: bare when it is letters, digits, '_' and '-', else quoted ("" for the empty
    key, "a.b" for a key with a dot), so that every field is one visible line."""
    text = (key if isinstance(key, str) and _BARE_KEY.fullmatch(key)
            else json.dumps(str(key), ensure_ascii=False))  # no surrogate pairs: TOML refuses them
    return f"{prefix}.{text}" if prefix else text


class SceneError(ValueError):
    """A scene that cannot be run; `field` is the dotted scene key at fault."""

    def __init__(self, field: str, message: str):
        field, message = _one_line(str(field)), _one_line(str(message))
        super().__init__(f"{field}: {message}")
        self.field, self.message = field, message

    def __reduce__(self):  # picklable, so rank 0 can broadcast it to the others
        return (SceneError, (self.field, self.message))


class SolverError(RuntimeError):
    """A time step that could not be completed."""

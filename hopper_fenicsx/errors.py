"""Errors a user can act on: each names the scene field (or the step) at fault."""


class SceneError(ValueError):
    """A scene that cannot be run; `field` is the dotted scene key at fault."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field, self.message = field, message

    def __reduce__(self):  # picklable, so rank 0 can broadcast it to the others
        return (SceneError, (self.field, self.message))


class SolverError(RuntimeError):
    """A time step that could not be completed."""

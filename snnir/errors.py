"""The one error of the IR: what is wrong, and where (a JSON path)."""

from __future__ import annotations

from neuroblimp.errors import UserError


class IRError(UserError, ValueError):
    """An invalid network; `path` is the JSON path of the first problem (`$.nodes[1].theta[2]`)."""

    def __init__(self, message: str, path: str = "$", *, source: str | None = None) -> None:
        self.path = path
        self.source = source
        where = f"{source}: {path}" if source else path
        super().__init__(message, where=where)

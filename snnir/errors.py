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

    def located(self, source: str | None) -> IRError:
        """This error naming the file it came from (unchanged if it already names one)."""
        if source is None or self.source is not None:
            return self
        return IRError(self.message, self.path, source=source)

"""The one error of the IR: what is wrong, and where (a JSON path).

`IRError` is a `ValueError`: `snnir` is a library that imports only numpy and `nbcore`'s file
plumbing, and its callers decide what a bad network means to them. The `neuroblimp` command's
error boundary prints it as one line (`file: $.path: message`) and exits 2, like a `UserError`.
"""

from __future__ import annotations


class IRError(ValueError):
    """An invalid network; `path` is the JSON path of the first problem (`$.nodes[1].theta[2]`)."""

    exit_code = 2

    def __init__(self, message: str, path: str = "$", *, source: str | None = None) -> None:
        self.message = message
        self.path = path
        self.source = source
        self.where = f"{source}: {path}" if source else path
        super().__init__(f"{self.where}: {message}")

    def located(self, source: str | None) -> IRError:
        """This error naming the file it came from (unchanged if it already names one)."""
        if source is None or self.source is not None:
            return self
        return IRError(self.message, self.path, source=source)

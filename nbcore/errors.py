"""Errors a user can act on.

Every package raises `UserError` (or a subclass) for bad input: the CLI's error boundary
(`nbcore.boundary`) prints its one-line message on stderr and exits with `exit_code`, without
a traceback, and removes the command's partial outputs. Anything else that escapes is a bug
and keeps its traceback (OS, memory and overflow errors are mapped by the boundary too).
"""

from __future__ import annotations


class UserError(Exception):
    """Bad input or bad use: printed as one line, exit code 2 unless said otherwise."""

    exit_code = 2
    #: True: the boundary keeps what the command wrote (the outputs show what went wrong)
    keep_outputs = False

    def __init__(self, message: str, *, where: str | None = None) -> None:
        self.message = message
        self.where = where
        super().__init__(f"{where}: {message}" if where else message)


class Diverged(UserError):
    """The command ran, but its result is a failure: a closed loop that diverged (SPEC
    section 5), an evolution whose best scored +inf. One line, exit 2; the outputs written
    so far are kept for inspection."""

    keep_outputs = True


class MissingExtra(UserError):
    """An optional dependency is not installed: names the extra that brings it."""

    exit_code = 3

    def __init__(self, module: str, extra: str) -> None:
        super().__init__(
            f"this needs the '{module}' package, which is not installed; "
            f"install it with: pip install 'neuroblimp[{extra}]'"
        )
        self.module = module
        self.extra = extra


def require(module: str, extra: str):  # noqa: ANN201 - returns a module
    """Import `module` or raise `MissingExtra` naming the pip extra that provides it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if exc.name is not None and exc.name.split(".")[0] != module.split(".")[0]:
            raise
        raise MissingExtra(module, extra) from None

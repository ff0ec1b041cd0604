"""The one error boundary of every command: a failure is one line on stderr, never a traceback.

    rc = boundary.run(func, args, user_errors=(IRError,))

What becomes one line, and its exit code:

- `UserError` (and the `user_errors` a caller adds, such as the IR's `IRError`): its message,
  its `exit_code` (2 unless said otherwise);
- an `OSError` (read-only file system, disk full, permission denied, not a folder, is a
  folder, ...): the path, the system's words and the errno name, exit 2;
- `MemoryError`: what could not be allocated, exit 2;
- `OverflowError` and `FloatingPointError` (a number that does not fit float64): exit 2;
- `KeyboardInterrupt`: exit 130; a closed stdout (`BrokenPipeError`): exit 0, silently.

Before the command runs, a number argument that is not finite (`--altitudes 1e400`, `--hold
nan`: argparse's `float` gives inf and nan) is refused naming its flag (`finite_arguments`).

Anything else is a bug and keeps its traceback. Around the command runs a journal of the files
it writes (`nbcore.outputs`): on any failure those files and the folders it created are
removed, so that a failed command leaves no partial outputs; a command that marked a folder
with `nbcore.outputs.keep` (a run folder `--resume` continues) keeps it, and the line says so.
"""

from __future__ import annotations

import argparse
import errno
import math
import sys
from collections.abc import Callable
from typing import Any

from nbcore import outputs
from nbcore.errors import UserError

#: errno -> what to do about it, appended to the system's words.
_HINTS = {
    errno.EROFS: "choose an output on a writable file system",
    errno.ENOSPC: "free some space or choose another disk",
    errno.EDQUOT: "free some space or choose another disk",
    errno.EACCES: "check the permissions or choose another output",
    errno.EPERM: "check the permissions or choose another output",
}


def describe(exc: BaseException, user_errors: tuple[type[BaseException], ...] = ()
             ) -> tuple[str, int] | None:
    """(one-line message, exit code) for a failure a user can act on; None for a bug."""
    if isinstance(exc, UserError) or (user_errors and isinstance(exc, user_errors)):
        return str(exc), int(getattr(exc, "exit_code", 2))
    if isinstance(exc, OSError):
        return os_error_line(exc), 2
    if isinstance(exc, MemoryError):
        what = str(exc).strip() or "an allocation failed"
        return (f"out of memory: {what.rstrip('.')}; ask for less (shorter durations, fewer "
                "frames or individuals)"), 2
    if isinstance(exc, OverflowError):
        return f"a number is too large for float64 arithmetic ({exc})", 2
    if isinstance(exc, FloatingPointError):
        return f"numeric failure ({exc})", 2
    return None


def os_error_line(exc: OSError) -> str:
    """'PATH: No space left on device (ENOSPC): free some space or choose another disk'."""
    name = errno.errorcode.get(exc.errno or -1)
    words = exc.strerror or str(exc) or exc.__class__.__name__
    if exc.errno == errno.ENOENT:
        words, name = "file not found", None
    text = f"{words} ({name})" if name else words
    hint = _HINTS.get(exc.errno or -1)
    if hint:
        text += f": {hint}"
    files = [f for f in (exc.filename, getattr(exc, "filename2", None)) if f is not None]
    return f"{' -> '.join(str(f) for f in files)}: {text}" if files else text


def run(func: Callable[[Any], Any], args: Any, *, prog: str = "neuroblimp",
        user_errors: tuple[type[BaseException], ...] = ()) -> int:
    """Run one command: its exit code, every failure a user can act on as one line."""
    with outputs.journal() as j:
        try:
            finite_arguments(args)
            return int(func(args) or 0)
        except BrokenPipeError:
            _quiet_stdout()
            return 0
        except KeyboardInterrupt:
            print(f"{prog}: interrupted{_cleanup(j, True)}", file=sys.stderr)
            return 130
        except BaseException as exc:
            found = describe(exc, user_errors)
            if found is None:
                # a bug: its traceback, but no half-written outputs either
                note = _cleanup(j, True)
                if note:
                    print(f"{prog}: internal error{note}", file=sys.stderr)
                raise
            message, code = found
            note = _cleanup(j, not getattr(exc, "keep_outputs", False))
            print(f"{prog}: error: {message}{note}", file=sys.stderr)
            return code


def finite_arguments(args: Any) -> None:
    """`UserError` naming the flag of a float argument that is inf or nan (a number beyond
    float64, such as 1e400, parses as inf); no command takes either."""
    if not isinstance(args, argparse.Namespace):
        return
    for name, value in vars(args).items():
        for v in value if isinstance(value, (list, tuple)) else (value,):
            if isinstance(v, float) and not math.isfinite(v):
                raise UserError(f"--{name.replace('_', '-')} {v}: not a finite number (inf, "
                                "nan, or a value beyond float64 such as 1e400)")


def _cleanup(j: outputs.Journal, remove: bool) -> str:
    removed = j.rollback() if remove else []
    parts = []
    if removed:
        shown = ", ".join(removed[:3]) + (f" and {len(removed) - 3} more" if len(removed) > 3
                                          else "")
        parts.append(f"removed the partial outputs {shown}")
    parts.extend(j.notes())
    return "".join(f"; {p}" for p in parts)


def _quiet_stdout() -> None:
    """After EPIPE, point stdout at /dev/null so that the interpreter's final flush is quiet."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass

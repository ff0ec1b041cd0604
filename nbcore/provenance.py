"""What every file the project writes records: version, git commit, command line, seed."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import shlex
import subprocess
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any

from nbcore import __version__

_ROOT = Path(__file__).resolve().parent.parent


@lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The commit of the source tree this package runs from, '+dirty' when modified."""
    if not (_ROOT / ".git").exists():
        return None
    try:
        sha = subprocess.run(
            ["git", "-C", str(_ROOT), "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(_ROOT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("+dirty" if dirty else "")


def command_line() -> str:
    """The command line of this process as a user would type it (arguments quoted for a shell
    where they need it): the program name shortened, and `python -m neuroblimp.cli`
    (`.../neuroblimp/cli.py` in sys.argv) recorded as the `neuroblimp` command it runs."""
    argv = list(sys.argv)
    if argv:
        prog = Path(argv[0])
        argv[0] = "neuroblimp" if (prog.name, prog.parent.name) == ("cli.py", "neuroblimp") \
            else os.path.basename(argv[0])
    return " ".join(shlex.quote(a) for a in argv)


def provenance(seed: int | None = None, **extra: Any) -> dict[str, Any]:
    """A dict to embed in every written file (JSON `provenance`, CSV `#` header lines)."""
    rec: dict[str, Any] = {
        "neuroblimp_version": __version__,
        "git_commit": git_commit(),
        "command": command_line(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
    }
    if seed is not None:
        rec["seed"] = int(seed)
    rec.update(extra)
    return rec

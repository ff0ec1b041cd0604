"""Import Lava safely.

Lava 0.10 calls `multiprocessing.set_start_method("fork")` when its message infrastructure is
imported, which raises "context has already been set" if anything else in the process (dask, a
multiprocessing Pool) has already fixed the start method. `require_lava()` imports that module
first and, when the method in force already is the one Lava asks for, lets the call pass.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
from typing import Any

from nbcore.errors import require

_MP_MODULE = "lava.magma.runtime.message_infrastructure.multiprocessing"


def require_lava() -> Any:
    """The `lava` package (one-line error naming the `[lava]` extra when missing)."""
    lava = require("lava", "lava")
    if _MP_MODULE in sys.modules or mp.get_start_method(allow_none=True) is None:
        return lava
    original = mp.set_start_method

    def tolerant(method: str | None, force: bool = False) -> None:
        if method == mp.get_start_method(allow_none=True):
            return
        original(method, force=force)

    mp.set_start_method = tolerant  # type: ignore[assignment]
    try:
        __import__(_MP_MODULE)
    finally:
        mp.set_start_method = original  # type: ignore[assignment]
    return lava

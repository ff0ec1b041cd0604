"""Sizes computed from arguments, refused before allocation when memory cannot hold them.

    n = steps(args.hold * len(waypoints), dt, "--hold")        # a finite, whole step count
    require_memory(n * BYTES_PER_STEP, "--hold", args.hold, "the trajectory")

`require_memory` compares an estimate with the memory available now (Linux `MemAvailable`,
capped by the cgroup's limit where there is one) and raises a one-line `UserError` naming the
flag, instead of letting numpy raise `MemoryError` (or the kernel kill the process) after
minutes of work. The estimates are deliberately generous (what the command holds at its
peak, with Python's per-row overhead); a size that passes can still be slow.
"""

from __future__ import annotations

import math
import os
from typing import Any

from nbcore.errors import UserError


def available_memory() -> int | None:
    """Bytes of memory this process can still allocate (None where it cannot be told)."""
    avail: int | None = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, AttributeError):
            avail = None
    limit = _cgroup_room()
    if limit is not None:
        avail = limit if avail is None else min(avail, limit)
    return avail


def _cgroup_room() -> int | None:
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            with open(limit_file) as fh:
                text = fh.read().strip()
            if text == "max":
                return None
            limit = int(text)
            with open(usage_file) as fh:
                usage = int(fh.read().strip())
        except (OSError, ValueError):
            continue
        if limit >= 2**60:              # cgroup v1's "no limit"
            return None
        return max(limit - usage, 0)
    return None


def human(nbytes: float) -> str:
    if not math.isfinite(nbytes):
        return "an unbounded amount"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if nbytes < 1024 or unit == "PiB":
            return f"{nbytes:.3g} {unit}" if unit != "B" else f"{int(nbytes)} B"
        nbytes /= 1024
    return f"{nbytes:.3g} PiB"  # pragma: no cover


def require_memory(nbytes: float, flag: str, value: Any = None, what: str = "") -> None:
    """Refuse `flag` (given `value`) when its estimated `nbytes` exceed the memory available."""
    avail = available_memory()
    if avail is None and math.isfinite(nbytes):
        return
    if math.isfinite(nbytes) and avail is not None and nbytes <= avail:
        return
    given = f"{flag} {value}" if value is not None else flag
    for_what = f" for {what}" if what else ""
    room = f"the {human(avail)} available" if avail is not None else "what this machine has"
    raise UserError(f"{given} needs about {human(nbytes)} of memory{for_what}, more than "
                    f"{room}; ask for less")


def steps(seconds: float, dt: float, flag: str) -> int:
    """`seconds / dt` as a whole number of steps, refused (naming `flag`) when it is not finite
    or does not fit a 64-bit count."""
    n = seconds / dt
    if not math.isfinite(n) or not 0 <= n < 2**62:
        raise UserError(f"{flag} {seconds!r} gives no usable number of {dt:g} s steps")
    return int(round(n))

"""Clocks of the loop: the monotonic clock on board, a virtual one for `fly --sim`.

Both offer `now()` (seconds, arbitrary origin) and `sleep_until(t)`. The loop reads time only
through these, so the same code runs in real time on the Pi and faster than real time in
simulation.
"""

from __future__ import annotations

import time


class MonotonicClock:
    """`time.monotonic`; `sleep_until` sleeps the difference (never backwards)."""

    virtual = False

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0:
            time.sleep(dt)


class VirtualClock:
    """Time that advances only when the loop sleeps: a simulation runs as fast as it computes.

    With `charge_compute=True` the real time the loop spends computing is added too, so deadline
    misses and drift mean what they mean on board (the soak uses it); otherwise the run is
    deterministic (the tests)."""

    virtual = True

    def __init__(self, start: float = 0.0, *, charge_compute: bool = False) -> None:
        self._offset = float(start)
        self._charge = charge_compute
        self._p0 = time.perf_counter()

    def now(self) -> float:
        if self._charge:
            return self._offset + (time.perf_counter() - self._p0)
        return self._offset

    def sleep_until(self, t: float) -> None:
        now = self.now()
        if t > now:
            self._offset += t - now

"""Altitude over frames: plausibility gates, then a window filter (numpy only).

`AltitudeFilter.update(t, range, valid)` returns the filtered altitude or None, and says why in
`reason`:

- "ok": an estimate from the readings in the window;
- "filling": fewer than `min_readings` accepted readings since the start or since data went
  stale;
- "stale": no accepted reading for `stale_timeout` s; the window is emptied, so the filter never
  repeats an old value forever.

Gates on each valid per-frame range: it must lie in `gate` and within `margin + max_climb_rate
* dt` of the current estimate. If the estimate itself was wrong (locked onto clutter), readings
that agree among themselves keep being rejected; after `reacquire` consecutive consistent
rejections the window restarts from them.

Methods: "authors" (15 readings, sorted, mean of the middle 9, as in the authors' code),
"median" (plain median of the window), "none" (the last accepted reading).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from nbcore.errors import UserError

FILTER_METHODS = ("authors", "median", "none")


class AltitudeFilter:
    def __init__(self, method: str = "authors", *, window: int = 15, keep: int = 9,
                 min_readings: int = 5, max_climb_rate: float = 1.0, margin: float = 0.15,
                 stale_timeout: float = 1.0, reacquire: int = 5,
                 gate: tuple[float, float] = (0.2, 4.0)) -> None:
        if method not in FILTER_METHODS:
            raise UserError(f"unknown filter {method!r} (choose from "
                            f"{', '.join(FILTER_METHODS)})")
        if not 1 <= keep <= window or not 1 <= min_readings <= window:
            raise UserError("filter needs 1 <= keep <= window and 1 <= min_readings <= window")
        if max_climb_rate <= 0 or stale_timeout <= 0 or margin < 0 or reacquire < 1:
            raise UserError("climb rate and stale timeout must be positive, margin >= 0, "
                            "reacquire >= 1")
        self.method, self.window, self.keep = method, window, keep
        self.min_readings = min_readings
        self.max_climb_rate, self.margin = max_climb_rate, margin
        self.stale_timeout, self.reacquire, self.gate = stale_timeout, reacquire, gate
        self.reset()

    def reset(self) -> None:
        self._buf: deque[float] = deque(maxlen=self.window)
        self._rejected: list[tuple[float, float]] = []
        self._t_last: float | None = None       # time of the last accepted reading
        self._est: float | None = None
        self._t_est: float | None = None
        self.reason = "filling"
        self.rejected = 0                       # readings the gates refused, in total

    def update(self, t: float, rng: float, valid: bool = True) -> float | None:
        """Feed one per-frame reading (time s, range m); returns the altitude or None."""
        if valid and math.isfinite(rng) and self.gate[0] <= rng <= self.gate[1]:
            if self._plausible(t, rng):
                self._accept(t, rng)
            else:
                self.rejected += 1
                self._rejected.append((t, rng))
                if self._consistent(self._rejected[-self.reacquire:]):
                    self._buf.clear()
                    for tr, r in self._rejected[-self.reacquire:]:
                        self._accept(tr, r)
                    self._rejected.clear()
        if self._t_last is not None and t - self._t_last > self.stale_timeout:
            self._buf.clear()
            self._t_last = None
            self._est = None
            self.reason = "stale"
            return None
        if len(self._buf) < self.min_readings:
            if self.reason != "stale" or self._buf:
                self.reason = "filling"
            return None
        self._est = self._combine()
        self._t_est = t
        self.reason = "ok"
        return self._est

    def _plausible(self, t: float, r: float) -> bool:
        if self._est is None or self._t_est is None:
            return True
        return abs(r - self._est) <= self.margin + self.max_climb_rate * abs(t - self._t_est)

    def _consistent(self, readings: list[tuple[float, float]]) -> bool:
        if len(readings) < self.reacquire:
            return False
        (t0, r0), *rest = readings
        return all(abs(r - r0) <= self.margin + self.max_climb_rate * abs(t - t0)
                   for t, r in rest)

    def _accept(self, t: float, r: float) -> None:
        self._buf.append(r)
        self._t_last = t
        self._rejected.clear()

    def _combine(self) -> float:
        vals = np.sort(np.fromiter(self._buf, float))
        if self.method == "none":
            return float(self._buf[-1])
        if self.method == "median":
            return float(np.median(vals))
        # partly filled: trim the same share as the authors' 15 -> 9
        n = len(vals)
        k = max(1, round(n * self.keep / self.window))
        lo = (n - k) // 2
        return float(vals[lo: lo + k].mean())


def filter_track(t: np.ndarray, rng: np.ndarray, valid: np.ndarray,
                 flt: AltitudeFilter | None = None) -> tuple[np.ndarray, list[str]]:
    """Filtered altitude per frame (NaN where the filter has none) and its reasons."""
    flt = flt or AltitudeFilter()
    out = np.full(len(t), np.nan)
    reasons = []
    for i, (ti, ri, vi) in enumerate(zip(t, rng, valid)):
        a = flt.update(float(ti), float(ri), bool(vi))
        if a is not None:
            out[i] = a
        reasons.append(flt.reason)
    return out, reasons

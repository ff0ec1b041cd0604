"""Replay a recording as if it were the device (the `radar.source` interface).

Frames come out at their recorded times (`t`), scaled by `speed`; `realtime=False` yields
them as fast as they are read, for batch runs.
"""

from __future__ import annotations

import time

from radar.frames import Frame, Recording
from radar.source import SourceEnded


class RecordingExhausted(SourceEnded):
    """Raised by `read_frame` after the last frame when not looping."""


class Replayer:
    def __init__(self, rec: Recording, *, realtime: bool = True, speed: float = 1.0,
                 loop: bool = False) -> None:
        if speed <= 0:
            from nbcore.errors import UserError
            raise UserError(f"replay speed must be positive, got {speed}")
        self.rec = rec
        self.params = rec.params
        skipped = rec.extra.get("skipped")
        self.skipped = int(skipped) if skipped is not None and skipped.shape == () else 0
        self.realtime, self.speed, self.loop = realtime, speed, loop
        self._i = 0
        self._lap = 0
        self._t0 = time.monotonic()
        self._duration = float(rec.t[-1] - rec.t[0]) + rec.params.frame_period

    def read_frame(self, timeout: float | None = None) -> Frame | None:
        if self._i >= len(self.rec):
            if not self.loop:
                raise RecordingExhausted(f"recording ended after {len(self.rec)} frames")
            self._i = 0
            self._lap += 1
        frame = self.rec.frame(self._i)
        t_rec = frame.t - float(self.rec.t[0]) + self._lap * self._duration
        if self.realtime:
            wait = self._t0 + t_rec / self.speed - time.monotonic()
            if timeout is not None and wait > timeout:
                time.sleep(max(timeout, 0.0))
                return None
            if wait > 0:
                time.sleep(wait)
        self._i += 1
        return Frame(frame.iq, t_rec, frame.number)

    def close(self) -> None:
        pass

    def __enter__(self) -> Replayer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

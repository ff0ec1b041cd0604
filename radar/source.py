"""The one interface every live frame source offers (device, replay, simulator).

The on-board loop consumes any of `Position2Go` (radar.device), `Replayer` (radar.replay) and
`SimulatedRadar` (radar.simulate) through these members only:

    params: RadarParams                  # chirp, ADC and frame shape of the frames it yields
    skipped: int                         # frames lost to corrupt or malformed data so far
    read_frame(timeout: float | None) -> Frame | None
        # the next frame, or None when none arrived within `timeout` s (None: wait forever);
        # never returns a partial frame; raises SourceEnded (a UserError) when the source
        # is gone for good (device unplugged, recording exhausted with loop off)
    close() -> None                      # also a context manager

`Frame.iq` is (rx, chirps, samples) complex64 in ADC codes with mid-scale removed; `Frame.t`
is seconds since the source opened (replay and simulator: the recording's own clock).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from nbcore.errors import UserError
from radar.frames import Frame, RadarParams


class SourceEnded(UserError):
    """The source will yield no more frames (unplugged, closed, recording exhausted)."""


@runtime_checkable
class FrameSource(Protocol):
    params: RadarParams
    skipped: int

    def read_frame(self, timeout: float | None = None) -> Frame | None: ...

    def close(self) -> None: ...

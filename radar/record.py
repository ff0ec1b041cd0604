"""Record frames from any `radar.source` into a `Recording` (saved with frames.save_recording)."""

from __future__ import annotations

import numpy as np

from nbcore.errors import UserError
from radar.frames import Recording
from radar.source import FrameSource, SourceEnded


def record(source: FrameSource, n_frames: int, *, timeout: float = 2.0) -> Recording:
    """`n_frames` frames; stops early (keeping what it has) when none comes for `timeout` s
    or the source ends (unplugged); `record_until` also says why it stopped."""
    return record_until(source, n_frames, timeout=timeout)[0]


def record_until(source: FrameSource, n_frames: int, *, timeout: float = 2.0
                 ) -> tuple[Recording, str | None]:
    """(the recording, why it stopped early or None): the frames received before a timeout
    or a disconnect are kept; only no frame at all is an error."""
    if n_frames < 1:
        raise UserError(f"need at least one frame to record, got {n_frames}")
    frames, times, numbers = [], [], []
    stopped: str | None = None
    while len(frames) < n_frames:
        try:
            f = source.read_frame(timeout)
        except SourceEnded as exc:          # unplugged, EIO: keep what arrived before
            if not frames:
                raise
            stopped = str(exc) or exc.__class__.__name__
            break
        if f is None:
            stopped = f"no frame for {timeout:g} s"
            break
        frames.append(f.iq)
        times.append(f.t)
        numbers.append(f.number)
    if not frames:
        raise UserError(f"no frame arrived within {timeout:g} s")
    t = np.asarray(times, float)
    rec = Recording(np.stack(frames).astype(np.complex64), source.params, t - t[0],
                    {"frame_number": np.asarray(numbers, np.int64),
                     "skipped": np.int64(source.skipped)})
    return rec, stopped

"""Record frames from any `radar.source` into a `Recording` (saved with frames.save_recording)."""

from __future__ import annotations

import numpy as np

from nbcore.errors import UserError
from radar.frames import Recording
from radar.source import FrameSource


def record(source: FrameSource, n_frames: int, *, timeout: float = 2.0) -> Recording:
    """`n_frames` frames; stops early (keeping what it has) when none comes for `timeout` s."""
    if n_frames < 1:
        raise UserError(f"need at least one frame to record, got {n_frames}")
    frames, times, numbers = [], [], []
    while len(frames) < n_frames:
        f = source.read_frame(timeout)
        if f is None:
            break
        frames.append(f.iq)
        times.append(f.t)
        numbers.append(f.number)
    if not frames:
        raise UserError(f"no frame arrived within {timeout:g} s")
    t = np.asarray(times, float)
    return Recording(np.stack(frames).astype(np.complex64), source.params, t - t[0],
                     {"frame_number": np.asarray(numbers, np.int64),
                      "skipped": np.int64(source.skipped)})

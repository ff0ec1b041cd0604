from __future__ import annotations

import numpy as np
import pytest

from nbcore.errors import UserError
from radar.frames import load_recording, save_recording
from radar.replay import RecordingExhausted, Replayer
from radar.simulate import Scene, simulate_recording
from radar.source import FrameSource


@pytest.fixture()
def rec(params):
    return simulate_recording(params, Scene(), np.linspace(1, 2, 6), np.zeros(6), seed=1)


def test_roundtrip(tmp_path, rec):
    save_recording(tmp_path / "r.npz", rec)
    back = load_recording(tmp_path / "r.npz")
    np.testing.assert_array_equal(back.iq, rec.iq)
    assert back.params == rec.params
    np.testing.assert_array_equal(back.extra["truth_range"], rec.extra["truth_range"])


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.pop("fs"), "missing scalar 'fs'"),
    (lambda d: d.update(iq=d["iq"][0]), "4 dimensions"),
    (lambda d: d.update(iq=d["iq"].real), "complex"),
    (lambda d: d.update(fs=np.array([1.0, 2.0])), "real scalar"),
    (lambda d: d.update(bandwidth=np.float64(-1)), "positive"),
    (lambda d: d.update(t=np.zeros(3)), "one per frame"),
    (lambda d: d.update(t=np.arange(6)[::-1] * 1.0), "non-decreasing"),
])
def test_malformed_recordings(tmp_path, rec, edit, match):
    save_recording(tmp_path / "r.npz", rec)
    with np.load(tmp_path / "r.npz") as z:
        d = {k: z[k] for k in z.files}
    edit(d)
    np.savez(tmp_path / "bad.npz", **d)
    with pytest.raises(UserError, match=match):
        load_recording(tmp_path / "bad.npz")


def test_replay_fast_in_order_then_exhausted(rec):
    src = Replayer(rec, realtime=False)
    assert isinstance(src, FrameSource)
    got = [src.read_frame() for _ in range(len(rec))]
    assert [f.number for f in got] == list(range(6))
    with pytest.raises(RecordingExhausted):
        src.read_frame()


def test_replay_realtime_waits_for_the_frame_time(rec):
    src = Replayer(rec, realtime=True, speed=1.0)
    assert src.read_frame(0.0).number == 0       # frame 0 is due at once
    assert src.read_frame(0.0) is None           # frame 1 is due in 150 ms
    fast = Replayer(rec, realtime=True, speed=1000.0)
    assert [fast.read_frame(1.0).number for _ in range(6)] == list(range(6))


def test_replay_loops(rec):
    src = Replayer(rec, realtime=False, loop=True)
    ts = [src.read_frame().t for _ in range(8)]
    assert np.all(np.diff(ts) > 0)

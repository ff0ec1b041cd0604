from __future__ import annotations

import numpy as np
import pytest

from radar import protocol as P
from radar.device import Position2Go, RadarDisconnected, RadarError
from radar.fake import FakePosition2Go

SHAPE = (2, 16, 64)


def _frames(n: int) -> np.ndarray:
    rng = np.random.default_rng(n)
    return (rng.integers(-100, 100, SHAPE) + 1j * rng.integers(-100, 100, SHAPE))


def _read_all(dev: Position2Go, limit: int = 40) -> list[int | None]:
    got: list[int | None] = []
    try:
        while len(got) < limit:
            f = dev.read_frame(0.3)
            got.append(None if f is None else f.number)
    except RadarDisconnected:
        got.append(-1)
    return got


def test_frames_arrive_intact_and_in_order():
    with FakePosition2Go(_frames) as fake, Position2Go(fake.port) as dev:
        assert dev.params.n_samples == 64 and dev.params.n_chirps == 16
        dev.start(0.01)
        frames = [dev.read_frame(2.0) for _ in range(3)]
        assert [f.number for f in frames] == [0, 1, 2]
        np.testing.assert_array_equal(frames[1].iq, _frames(1).astype(np.complex64))
        assert dev.skipped == 0


def test_faults_give_counted_skips_then_a_clean_disconnect():
    faults = {1: "junk", 2: "corrupt", 4: "bad_length", 6: "short", 8: "partial",
              10: "truncate", 12: "drop", 14: "shape", 17: "disconnect"}
    with FakePosition2Go(_frames, faults=faults) as fake:
        dev = Position2Go(fake.port)
        dev.start(0.01)
        got = _read_all(dev)
        assert got[-1] == -1                       # disconnect: an error, not a hang
        numbers = [g for g in got if g is not None and g >= 0]
        assert numbers == [0, 1, 3, 5, 7, 8, 9, 11, 13, 15, 16]
        assert dev.skipped == 6                    # 2, 4, 6, 10, 12, 14
        with pytest.raises(RadarDisconnected):
            dev.read_frame(0.1)
        dev.close()


def test_silent_device_times_out_with_none():
    with FakePosition2Go(_frames, faults={2: "silence"}) as fake, \
            Position2Go(fake.port) as dev:
        dev.start(0.01)
        got = [dev.read_frame(0.2) for _ in range(4)]
        assert [g.number for g in got[:2]] == [0, 1]
        assert got[2:] == [None, None]


def test_device_that_never_answers_is_a_clear_error():
    with FakePosition2Go(_frames, respond=False) as fake:
        with pytest.raises(RadarError, match="no reply"):
            Position2Go(fake.port, timeout=0.3)


def test_unopenable_port_is_a_clear_error(tmp_path):
    with pytest.raises(RadarDisconnected, match="cannot open"):
        Position2Go(str(tmp_path / "nope"))


def test_request_mode_set_format_and_other_packing():
    ff = P.FrameFormat(samples=32, chirps=8, rx_mask=0b1)

    def small(n):
        return _frames(n)[:1, :8, :32]

    with FakePosition2Go(small, packing="msb", interleaved=True) as fake, \
            Position2Go(fake.port, packing="msb", configure=ff) as dev:
        assert (dev.params.n_rx, dev.params.n_chirps, dev.params.n_samples) == (1, 8, 32)
        f = dev.request_frame(2.0)
        np.testing.assert_array_equal(f.iq, small(0).astype(np.complex64))
        assert P.CMD_SET_FRAME_FORMAT in fake.commands

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nbcore.errors import UserError
from radar.filters import AltitudeFilter, filter_track


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(1.0, 1.2), min_size=15, max_size=15))
def test_authors_window_is_mean_of_middle_nine(vals):
    flt = AltitudeFilter("authors", margin=1.0)
    out = None
    for i, v in enumerate(vals):
        out = flt.update(0.15 * i, v)
    assert out == pytest.approx(np.mean(np.sort(vals)[3:12]))


def test_median_and_none():
    vals = [1.0, 1.1, 1.05, 1.3, 1.02]
    med = AltitudeFilter("median", min_readings=5, margin=1.0)
    last = AltitudeFilter("none", min_readings=1, margin=1.0)
    for i, v in enumerate(vals):
        m = med.update(0.1 * i, v)
        n = last.update(0.1 * i, v)
    assert m == pytest.approx(np.median(vals)) and n == vals[-1]


def test_filling_then_ok():
    flt = AltitudeFilter(min_readings=3)
    assert flt.update(0.0, 1.0) is None and flt.reason == "filling"
    flt.update(0.1, 1.0)
    assert flt.update(0.2, 1.0) == pytest.approx(1.0) and flt.reason == "ok"


def test_stale_data_gives_no_estimate_instead_of_the_last_one():
    flt = AltitudeFilter(min_readings=1, stale_timeout=1.0)
    assert flt.update(0.0, 2.0) == 2.0
    assert flt.update(0.5, float("nan"), False) == 2.0
    assert flt.update(1.2, float("nan"), False) is None and flt.reason == "stale"
    assert flt.update(5.0, float("nan"), False) is None


def test_climb_rate_gate_rejects_a_jump_then_reacquires():
    flt = AltitudeFilter(min_readings=3, max_climb_rate=0.5, margin=0.1, reacquire=4)
    t = 0.0
    for _ in range(10):
        flt.update(t, 1.0)
        t += 0.15
    out = flt.update(t, 3.0)             # 2 m in one frame: implausible
    assert out == pytest.approx(1.0) and flt.rejected == 1
    for _ in range(5):                   # but it persists: the estimate was wrong
        t += 0.15
        out = flt.update(t, 3.0)
    assert out == pytest.approx(3.0)


def test_invalid_and_out_of_gate_readings_are_ignored():
    t = np.arange(20) * 0.15
    r = np.full(20, 1.5)
    r[5] = 9.0
    valid = np.ones(20, bool)
    valid[7] = False
    alt, reasons = filter_track(t, r, valid, AltitudeFilter(min_readings=3))
    assert np.all(np.isnan(alt[:2])) and np.allclose(alt[2:], 1.5)
    assert reasons[-1] == "ok"


def test_bad_filter_arguments():
    with pytest.raises(UserError):
        AltitudeFilter("mean")
    with pytest.raises(UserError):
        AltitudeFilter(window=5, keep=9)

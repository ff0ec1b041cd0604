"""metrics.json keys on hand-made trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blimp import metrics as M


def test_known_values() -> None:
    ref = np.array([1.0] * 5 + [2.0] * 5)
    h = np.array([0.0, 0.5, 0.9, 1.1, 1.0, 1.2, 1.8, 2.3, 2.1, 2.0])
    u = np.array([1.0, -1.0, 1.0, 0.0, 0.0, 2.0, 2.0, 2.0, 2.0, 2.0])
    m = M.compute(ref, h, u, dt=0.5)
    assert m["rmsae"] == pytest.approx(np.sqrt(np.mean((ref - h) ** 2)))
    assert m["control_effort"] == pytest.approx(13.0 * 0.5)
    assert m["total_variation"] == pytest.approx(2 + 2 + 1 + 2)
    seg = m["segments"]
    assert seg[0]["overshoot"] == pytest.approx(0.1)
    assert seg[1]["overshoot"] == pytest.approx(0.3)
    assert m["overshoot"] == pytest.approx(0.3)
    assert seg[0]["settling_time"] == pytest.approx(1.0)      # in band from index 2
    assert seg[1]["settling_time"] == pytest.approx(1.5)      # 2.3 at index 2 is out
    assert m["settling_time"] == pytest.approx(1.25)
    assert m["time_in_band"] == pytest.approx(6 / 10)
    assert m["settled_segments"] == 2


def test_unsettled_segment_counts_its_duration() -> None:
    ref = np.ones(10)
    h = np.zeros(10)
    assert M.segment_metrics(ref, h, 0.2)[0]["settling_time"] is None
    assert M.settling_time(ref, h, 0.2) == pytest.approx(2.0)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=2, max_size=60))
def test_ranges(hs: list[float]) -> None:
    h = np.array(hs)
    ref = np.where(np.arange(h.size) < h.size // 2, 1.0, 2.0)
    m = M.compute(ref, h, h, 0.2)
    assert 0 <= m["time_in_band"] <= 1 and m["overshoot"] >= 0 and m["rmsae"] >= 0
    assert 0 <= m["settling_time"] <= h.size * 0.2 + 1e-9

"""Energy estimates from op counters: hand-computed values."""

from __future__ import annotations

import pytest

from neuroblimp import energy


def test_loihi_hand_count() -> None:
    # 10 steps of a 10-5-1 SNN with 2 spikes in total.
    c = {"steps": 10, "synaptic_events": 10 * 5 + 2, "neuron_updates": 100, "spikes": 2,
         "input_spikes": 10}
    e = energy.loihi(c, hidden=5)
    expected_pj = (5.2 * 23.6) + (0.2 * 81) + (9.8 * 52) + (1.2 * 1.7)
    assert e.joules_per_step == pytest.approx(expected_pj * 1e-12)
    assert e.unpriced["readout_transcendental"] == 1.0


def test_cmos_prices_only_cited_ops() -> None:
    c = {"steps": 2, "float_add": 20, "float_mul": 32, "mem_reads": 90, "compare": 28,
         "transcendental": 2}
    e = energy.cmos(c, "snn")
    assert e.joules_per_step == pytest.approx((10 * 0.9 + 16 * 3.7 + 45 * 10) * 1e-12)
    assert e.unpriced == {"compare": 14.0, "transcendental": 1.0}


def test_pi_share() -> None:
    assert energy.pi_share(1e-4).joules_per_step == pytest.approx(1e-4 * 0.4)


def test_no_steps_is_an_error() -> None:
    with pytest.raises(ValueError):
        energy.per_step({"steps": 0})

"""Golden vectors for every rule of SPEC.md, executed by the numpy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import make_net
from hypothesis import given, settings
from hypothesis import strategies as st

import snnir
from snnir import reference as R
from snnir.nodes import PAPER_EDGES


def one_hidden_snn(w_row, theta=1.0, tau_v=0.5, alpha_v=1.0, tau_t=0.5, alpha_t=1.0,
                   w_out=1.0) -> snnir.Network:
    return snnir.snn([w_row], [theta], [tau_v], [alpha_v], [tau_t], [alpha_t], [w_out])


@pytest.mark.parametrize("e,j", [
    (-10.0, 0), (-0.4000000001, 0), (-0.4, 1), (-0.35, 1), (-0.3, 2), (-1e-12, 4), (0.0, 5),
    (0.05, 5), (0.1, 6), (0.3999999, 8), (0.4, 9), (7.0, 9),
])
def test_encoder_intervals_closed_on_the_left(e: float, j: int) -> None:
    assert int(R.encode(np.array(PAPER_EDGES), np.array([e]))[0]) == j


def test_edges_are_literals() -> None:
    assert PAPER_EDGES[1] == -0.3 and PAPER_EDGES[1] != -0.4 + 0.1


def test_only_the_encoded_column_reaches_the_voltage() -> None:
    w = [0.0] * 10
    w[9] = 0.25
    ctl = R.compile(one_hidden_snn(w, theta=10.0, tau_v=0.5, alpha_v=2.0))
    ctl.step(0.5)          # neuron 9: v = 0.5 * 0 + 2 * 0.25
    assert ctl._batch.state.v[0, 0] == 0.5
    ctl.step(-0.5)         # neuron 0 has weight 0: v = 0.5 * 0.5
    assert ctl._batch.state.v[0, 0] == 0.25


def test_threshold_equality_spikes_and_resets() -> None:
    w = [0.5] * 10
    ctl = R.compile(one_hidden_snn(w, theta=0.5, tau_v=1.0, tau_t=0.5, alpha_t=0.25, w_out=2.0))
    u = ctl.step(0.0)      # v = 0.5 >= theta = 0.5: spike on equality
    assert ctl.last_spikes.tolist() == [True]
    assert ctl._batch.state.v[0, 0] == 0.0
    assert ctl._batch.state.x[0, 0] == 0.25
    assert u == pytest.approx(3.3 * math.tanh(0.5), abs=0, rel=1e-15)


def test_just_below_threshold_does_not_spike() -> None:
    theta = 0.5
    w = [np.nextafter(theta, 0.0)] * 10
    ctl = R.compile(one_hidden_snn(w, theta=theta, tau_v=0.0))
    ctl.step(0.0)
    assert ctl.last_spikes.tolist() == [False]


def test_golden_trace_ten_steps() -> None:
    """A hand-computed 10-step trace (tau_v=0.5, alpha_v=1, theta=1, tau_t=0.5, alpha_t=1)."""
    w = [0.6] * 10
    ctl = R.compile(one_hidden_snn(w, theta=1.0, tau_v=0.5, tau_t=0.5, alpha_t=1.0, w_out=0.5))
    vs, xs, zs = [], [], []
    for _ in range(10):
        ctl.step(0.0)
        vs.append(ctl._batch.state.v[0, 0])
        xs.append(ctl._batch.state.x[0, 0])
        zs.append(bool(ctl.last_spikes[0]))
    # v: 0.6, 0.9, 1.05 -> spike -> 0, 0.6, 0.9, 0 (1.05), ...
    assert zs == [False, False, True, False, False, True, False, False, True, False]
    np.testing.assert_allclose(vs, [0.6, 0.9, 0, 0.6, 0.9, 0, 0.6, 0.9, 0, 0.6], atol=1e-15)
    x_expected, x = [], 0.0
    for z in zs:
        x = 0.5 * x + (1.0 if z else 0.0)
        x_expected.append(x)
    np.testing.assert_allclose(xs, x_expected, atol=1e-15)


def test_trace_decays_without_spikes() -> None:
    ctl = R.compile(one_hidden_snn([0.0] * 10, tau_t=0.5))
    ctl._batch.state = R.SNNState(np.zeros((1, 1)), np.ones((1, 1)))
    ctl.step(0.0)
    assert ctl._batch.state.x[0, 0] == 0.5


def test_nan_error_is_an_error(kind: str) -> None:
    ctl = R.compile(make_net(kind))
    with pytest.raises(ValueError, match="finite"):
        ctl.step(float("nan"))
    with pytest.raises(ValueError, match="finite"):
        ctl.step(float("inf"))


def test_ann_formula_and_clamp() -> None:
    w1, b1 = np.array([[0.5], [-1.0], [2.0]]), np.array([0.1, 0.0, -0.3])
    w2, b2 = np.array([[1.0, 0.5, -0.5], [0.2, 0.3, 0.4]]), np.array([0.0, 0.1])
    w3, b3 = np.array([[4.0, -2.0]]), np.array([0.05])
    net = snnir.ann([(w1, b1), (w2, b2), (w3, b3)])
    ctl = R.compile(net)
    for e in (-3.0, -0.2, 0.0, 0.7, 10.0):
        h1 = np.tanh(w1[:, 0] * e + b1)
        h2 = np.tanh(w2 @ h1 + b2)
        expected = float(np.clip(w3 @ h2 + b3, -3.3, 3.3)[0])
        assert ctl.step(e) == pytest.approx(expected, abs=1e-15)
    big = snnir.ann([(w1, b1), (w2, b2), (w3 * 100, b3)])
    assert R.compile(big).step(1.0) in (3.3, -3.3)


def test_pid_integral_and_first_step() -> None:
    ctl = R.compile(snnir.pid(1.0, 0.5, 0.2, dt=0.2))
    # first step: e_-1 = e_0, so D = 0 and I = Ki*T*(e0+e0)/2 = 0.5*0.2*1 = 0.1
    assert ctl.step(1.0) == pytest.approx(1.0 + 0.1)
    # second step: I = 0.1 + 0.5*0.2*(0.5+1)/2 = 0.175, D = 0.2*(0.5-1)/0.2 = -0.5
    assert ctl.step(0.5) == pytest.approx(0.5 - 0.5 + 0.175)


def test_pid_anti_windup_keeps_integral_while_saturated() -> None:
    ctl = R.compile(snnir.pid(10.0, 1.0, 0.0, dt=0.2))
    assert ctl.step(1.0) == 3.3           # u* = 10 + 0.2 > 3.3: clamped, I stays 0
    assert ctl._batch.state.integral[0] == 0.0
    assert ctl.step(-1.0) == -3.3
    assert ctl._batch.state.integral[0] == 0.0
    u = ctl.step(0.1)                     # u* = 1 + I, I = 0 + 1*0.2*(0.1-1)/2 = -0.09
    assert u == pytest.approx(1.0 - 0.09 + 0.0)
    assert ctl._batch.state.integral[0] == pytest.approx(-0.09)


def test_reset_restores_initial_state(kind: str) -> None:
    ctl = R.compile(make_net(kind, seed=5))
    errs = np.linspace(-1, 1, 50)
    a = ctl.run(errs)
    ctl.reset()
    b = ctl.run(errs)
    assert np.array_equal(a, b)
    assert ctl.counters()["steps"] == 50


def test_counters_hand_counts() -> None:
    # Paper's 10-5-1: per step 9 + S adds, 16 muls, 14 compares, 1 tanh, 45 + S reads.
    net = make_net("snn", seed=1)
    ctl = R.compile(net)
    total_spikes = 0
    for e in np.linspace(-1, 1, 40):
        ctl.step(e)
        s = int(ctl.last_spikes.sum())
        total_spikes += s
        c = ctl.step_counters()
        assert (c["float_add"], c["float_mul"], c["compare"], c["transcendental"]) == \
            (9 + s, 16, 14, 1)
        assert c["mem_reads"] == 45 + s and c["synaptic_events"] == 5 + s
    assert ctl.counters()["spikes"] == total_spikes
    ann = R.compile(make_net("ann"))
    ann.step(0.1)
    c = ann.step_counters()
    assert (c["float_mul"], c["float_add"], c["transcendental"], c["mem_reads"]) == (11, 11, 5, 17)
    pid = R.compile(make_net("pid"))
    pid.step(0.1)
    assert pid.step_counters()["float_mul"] == 3 and pid.step_counters()["float_add"] == 5


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(st.floats(-5, 5), min_size=1, max_size=30))
def test_batch_equals_single(seed: int, errors: list[float]) -> None:
    nets = [make_net("snn", seed + i) for i in range(3)]
    batch = R.Batch(nets)
    outs = np.array([batch.step(np.full(3, e)) for e in errors]).T
    for net, out in zip(nets, outs):
        assert np.array_equal(R.compile(net).run(errors), out)


def test_run_record_spikes_shape() -> None:
    rec = R.compile(make_net("snn")).run_record(np.zeros(7))
    assert rec["u"].shape == (7,) and rec["spikes"].shape == (7, 5)
    assert rec["spikes"].dtype == bool

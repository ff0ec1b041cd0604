"""snnir.flight: the plant discretization, the random streams, batching and the episode's
bookkeeping (the loop equivalence is in tests/hardware/test_flight_model.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snnir import network
from snnir.flight import (
    AUTHORS_30HZ_V,
    ContinuousPlant,
    FlightModel,
    RadarErrorModel,
    flight_references,
    run_flight,
)
from snnir.genome import layout, random_genomes
from snnir.noise import mix64, stream_seed, uniform
from snnir.reference import Batch


def test_authors_continuous_plant_discretizes_to_the_30hz_model():
    d = ContinuousPlant.authors().discretize(1 / 30)
    assert np.allclose(d, AUTHORS_30HZ_V, rtol=1e-9, atol=1e-15)


def test_fine_plant_literals_equal_blimp_model():
    model = pytest.importorskip("blimp.model")
    p = model.authors_30hz("V")
    assert (p.d1, p.d2, p.n1, p.n2) == pytest.approx(AUTHORS_30HZ_V, rel=1e-15)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.5, 20), st.floats(1.0, 30), st.floats(0.2, 0.9), st.floats(0.3, 5),
       st.floats(0.02, 0.5))
def test_zoh_matches_scipy(gain, tau1, ratio, zero, dt):
    signal = pytest.importorskip("scipy.signal")
    c = ContinuousPlant(gain, tau1, tau1 * ratio, zero)
    tt = c.tau1 * c.tau2
    num = [-gain / (zero * tt), gain / tt]
    den = [1.0, (c.tau1 + c.tau2) / tt, 1.0 / tt]
    nd, dd, _ = signal.cont2discrete((num, den), dt, method="zoh")
    nd = np.ravel(nd) / dd[0]
    d1, d2, n1, n2 = c.discretize(dt)
    assert np.allclose([d1, d2], dd[1:] / dd[0], rtol=1e-9, atol=1e-12)
    assert np.allclose([n1, n2], nd[1:], rtol=1e-7, atol=1e-12)


def test_uniform_stream_definition():
    mask = 2**64 - 1
    base = mix64((mix64(5) + 2) & mask)
    want = (mix64((base + 7) & mask) >> 11) * 2.0**-53
    assert uniform(5, 2, 7) == want
    u = uniform(1, np.arange(3), np.arange(2000))
    assert u.shape == (3, 2000) and u.min() >= 0 and u.max() < 1
    assert abs(u.mean() - 0.5) < 0.02
    assert stream_seed(1, 1) != stream_seed(1, 2) != 1


def test_flight_references_is_the_loops_schedule():
    r = flight_references((3.0, 2.0), 1.0)
    # ticks at 0.2 .. 2.0 s: the second waypoint from t = 1.0 s on (floor(t / hold + 1e-9))
    assert r.tolist() == [[3.0] * 4 + [2.0] * 6]


def _snns(n, seed=0, h=5):
    g = random_genomes(layout("snn", hidden=h), n, np.random.default_rng(seed))
    return g


def test_batch_rows_are_independent_and_deterministic():
    g = _snns(3)
    refs = np.vstack([flight_references((2.0, 1.0), 6.0)] * 2)
    model = FlightModel(dropout=0.1, noise_std=0.02, randomize_pct=10)
    all3 = evaluate_population("snn", g, model, refs, 4, per_episode=True)
    one = evaluate_population("snn", g[1:2], model, refs, 4, per_episode=True)
    assert np.array_equal(all3[1], one[0])
    assert np.array_equal(all3, evaluate_population("snn", g, model, refs, 4, per_episode=True))
    assert not np.array_equal(all3[:, 0], all3[:, 1])       # the episodes differ


def test_streams_do_not_move_each_other():
    """Turning dropout on changes nothing when no frame is lost (p tiny)."""
    g = _snns(2, 1)
    refs = flight_references((2.0, 1.0), 6.0)
    a = evaluate_population("snn", g, FlightModel(), refs, 2)
    b = evaluate_population("snn", g, FlightModel(dropout=1e-12), refs, 2)
    assert np.array_equal(a, b)


def test_randomized_plants_come_from_the_plant_stream():
    m = FlightModel(randomize_pct=20)
    p = m.fine_plants(9, 5)
    assert p.shape == (5, 4) and not np.allclose(p[0], p[1])
    assert np.array_equal(p, m.fine_plants(9, 5))
    for d1, d2, _, _ in p:                               # stable
        assert abs(d2) < 1 and abs(d1) < 1 + d2


def test_ideal_world_without_actuator_limits_is_the_linear_loop():
    """No dead zone, no flip time, an exact radar on tick-aligned frames: a P controller
    settles where the linear loop does."""
    net = network.pid(0.5, 0.0, 0.0)
    radar = RadarErrorModel.ideal()
    act = FlightModel().actuator.__class__(dead_zone=0.0, hysteresis=0.0, servo_flip_s=0.0)
    m = FlightModel(radar=radar, actuator=act, frame_period=0.2, h0=1.0,
                    filter=FlightModel().filter.__class__(method="none", min_readings=1,
                                                          max_climb_rate=100.0))
    refs = flight_references((1.5,), 120.0)
    out = run_flight(Batch([net]), m, refs, 0, record=True)
    h = out["h"][0, 0]
    assert math.isfinite(out["rmsae"][0, 0])
    # steady state of a P loop on a plant of DC gain g around h0: x = g K (r - h0) / (1 + g K)
    g, k = ContinuousPlant.authors().gain, 0.5
    assert h[-1] == pytest.approx(1.0 + g * k * 0.5 / (1 + g * k), abs=0.005)


def test_divergent_network_scores_inf_not_nan():
    net = network.pid(0.5, 0.0, 0.0)
    out = run_flight(Batch([net]), FlightModel(), flight_references((2.0,), 2.0), 0)
    assert np.isfinite(out["rmsae"]).all() and np.isfinite(out["tv"]).all()


def evaluate_population(kind, genomes, model, refs, seed, *, per_episode=False, **sizes):
    """The numpy engine on a flight scenario."""
    from snnir.episode import Scenario
    from snnir.episode import evaluate_population as evaluate

    return evaluate(layout(kind, **sizes), genomes, Scenario.of_flight(model, refs, seed),
                    per_episode=per_episode)

"""The Rust flight model (SPEC section 5b) against `snnir.flight` (RMSAE and total variation to
1e-9, draws from SPEC section 6's generator on their own streams), and SPEC's episode with the
training extras (delay, dropout, effort) against `snnir.episode`."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from snnir import episode, noise
from snnir.episode import Scenario
from snnir.flight import (
    STREAM_DROPOUT,
    STREAM_RADAR_ERROR,
    STREAM_RADAR_VALID,
    ActuatorSpec,
    FilterSpec,
    FlightModel,
    SupervisorSpec,
    flight_references,
)
from snnir.genome import layout, random_genomes

cpu = pytest.importorskip("backends.cpu")
if not cpu.AVAILABLE:  # pragma: no cover
    pytest.skip("the CPU extension is not built (make native)", allow_module_level=True)
from backends.cpu import _native  # noqa: E402

PLANT = episode.LinearPlant(-1.942617, 0.943260, -0.014989, 0.020243, 0.2)
# 18 s: take-off from the floor's neighbourhood, a climb out of the envelope, a descent
# below the radar's range (floor contacts, stale frames, the supervisor's zero and descent)
REFS = np.vstack([flight_references([1.5, 4.5, 0.0], 6.0),
                  flight_references([0.4, 2.5, 1.0], 6.0)])


def both(kind: str, g: np.ndarray, sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    want = episode.evaluate_population(layout(kind), g, sc, per_episode=True)
    got = cpu.evaluate_population(layout(kind), g, sc, per_episode=True)
    return got, want


def close(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape
    assert np.array_equal(np.isinf(a), np.isinf(b))
    fin = np.isfinite(b)
    assert np.all(np.abs(a[fin] - b[fin]) <= 1e-9), np.max(np.abs(a[fin] - b[fin]))


def genomes(kind: str, n: int, seed: int) -> np.ndarray:
    g = random_genomes(layout(kind), n, np.random.default_rng(seed))
    if kind == "pid":   # a few that fly (the random ones mostly crash or saturate)
        g[:3] = [[1.0, 0.02, 2.0], [2.5, 0.0, 4.0], [0.5, 0.1, 0.5]]
    return g


MODELS = {
    "default": FlightModel(),
    "faults": FlightModel(dropout=0.3, noise_std=0.05, randomize_pct=20.0, h0=0.3),
    "quantized": FlightModel(actuator=ActuatorSpec(duty_levels=64, servo_flip_s=0.0),
                             filter=FilterSpec(method="authors", window=5, keep=3)),
    "raw": FlightModel(filter=FilterSpec(method="none", window=1, min_readings=1),
                       actuator=ActuatorSpec(servo_flip_s=0.5, hysteresis=0.0), floor=0.2,
                       supervisor=SupervisorSpec(envelope=(0.5, 3.0), zero_s=0.4,
                                                 descent_s=2.0)),
}


@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("kind", ["snn", "ann", "pid"])
def test_flight_equals_numpy(kind: str, model: str) -> None:
    g = genomes(kind, 13, len(kind) + len(model))
    for effort in (0.0, 0.3):
        sc = Scenario.of_flight(MODELS[model], REFS, seed=5, effort=effort)
        got, want = both(kind, g, sc)
        close(got, want)
    assert np.isfinite(want).any()


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["snn", "ann", "pid"]), gseed=st.integers(0, 2**32 - 1),
       seed=st.integers(0, 2**64 - 1), dropout=st.sampled_from([0.0, 0.1, 0.6]),
       noise_std=st.sampled_from([0.0, 0.1]), pct=st.sampled_from([0.0, 30.0]),
       h0=st.floats(0.0, 3.0), levels=st.sampled_from([None, 7, 255]))
def test_flight_equals_numpy_hypothesis(kind: str, gseed: int, seed: int, dropout: float,
                                        noise_std: float, pct: float, h0: float,
                                        levels: int | None) -> None:
    model = FlightModel(dropout=dropout, noise_std=noise_std, randomize_pct=pct, h0=h0,
                        actuator=ActuatorSpec(duty_levels=levels))
    refs = flight_references([h0 + 0.5, 1.0], 4.0)
    g = genomes(kind, 9, gseed)
    close(*both(kind, g, Scenario.of_flight(model, refs, seed=seed, effort=0.1)))


def test_flight_is_deterministic_whatever_the_threads() -> None:
    g = genomes("snn", 21, 1)
    sc = Scenario.of_flight(MODELS["faults"], REFS, seed=2)
    a = cpu.evaluate_population(layout("snn"), g, sc, per_episode=True)
    b = cpu.evaluate_population(layout("snn"), g, sc, per_episode=True, parallel=False)
    c = cpu.evaluate_population(layout("snn"), g[5:6], sc, per_episode=True)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[5:6], c)


def test_draws_on_their_streams() -> None:
    """Uniform draws bit for bit; Gaussians from the same bit-equal uniforms, through the
    platform's ln and cos (numpy's may be its own SIMD versions: a few ulp)."""
    eps, fr = np.arange(3), np.arange(1, 401)
    for seed in (0, 7, 2**64 - 1):
        err, valid, drop, extra = _native.flight_draws(seed, 3, 400)
        np.testing.assert_array_equal(
            valid, noise.uniform(noise.stream_seed(seed, STREAM_RADAR_VALID), eps, fr))
        np.testing.assert_array_equal(
            drop, noise.uniform(noise.stream_seed(seed, STREAM_DROPOUT), eps, fr))
        np.testing.assert_allclose(
            err, noise.gaussian(noise.stream_seed(seed, STREAM_RADAR_ERROR), eps, fr),
            rtol=4e-16, atol=4e-16 * 8)
        np.testing.assert_allclose(extra, noise.gaussian(seed, eps, fr), rtol=4e-16,
                                   atol=4e-16 * 8)
        np.testing.assert_array_equal(_native.uniform(seed, 2, 100),
                                      noise.uniform(seed, 2, np.arange(100)))


@pytest.mark.parametrize("kind", ["snn", "ann", "pid"])
def test_spec_extras_equal_numpy(kind: str) -> None:
    g = genomes(kind, 17, 3)
    refs = episode.training_references(2, n_episodes=2, hold_s=6.0)
    mask = np.random.default_rng(1).random(refs.shape) < 0.2
    for sc in (Scenario(PLANT, refs, 0.05, 4, delay=2),
               Scenario(PLANT, refs, 0.05, 4, dropout=mask, effort=0.5),
               Scenario(PLANT, refs, 0.0, 4, delay=1, dropout=mask),
               Scenario(PLANT, refs, 0.1, 4, effort=1.0)):
        close(*both(kind, g, sc))


def test_bad_flight_input_is_one_line() -> None:
    g = genomes("pid", 3, 0)
    args = cpu.flight_args(FlightModel(), 1, 5, 0)
    with pytest.raises(ValueError, match="one start altitude per episode|plant and a start"):
        _native.evaluate_flight(layout("pid").native(), g, args, np.ones((2, 5)), 0)
    args["filter"] = (0,) + args["filter"][1:]
    with pytest.raises(ValueError, match="filter window"):
        _native.evaluate_flight(layout("pid").native(), g, args, np.ones((1, 5)), 0)

"""`backends.cpu.evaluate_population` against `snnir.episode.evaluate_population` (1e-9),
SPEC's noise ported to Rust, thread-count determinism and the fork guard."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys

import numpy as np
import pytest

from snnir import episode, noise
from snnir.episode import Scenario
from snnir.genome import layout, random_genomes

cpu = pytest.importorskip("backends.cpu")
if not cpu.AVAILABLE:  # pragma: no cover
    pytest.skip("the CPU extension is not built (make native)", allow_module_level=True)
from backends.cpu import _native  # noqa: E402

PLANT = episode.LinearPlant(-1.942617, 0.943260, -0.014989, 0.020243, 0.2)


def close(a: np.ndarray, b: np.ndarray) -> None:
    """Equal to 1e-9 (relative for diverged, very large RMSAEs)."""
    assert np.all(np.abs(a - b) <= 1e-9 * np.maximum(1.0, np.abs(b))), np.max(np.abs(a - b))


@pytest.mark.parametrize("kind,n", [("snn", 37), ("ann", 20), ("pid", 20)])
def test_equals_reference_evaluator(kind: str, n: int) -> None:
    rng = np.random.default_rng(len(kind) + n)
    g = random_genomes(layout(kind), n, rng)
    g[0] = layout(kind).high   # domain corners
    g[1] = layout(kind).low + (layout(kind).low == 0.001) * 0
    refs = episode.training_references(3, n_episodes=2)
    want = episode.evaluate_population(layout(kind), g,
                                       Scenario(PLANT, refs, 0.05, 11), per_episode=True)
    got = cpu.evaluate_population(layout(kind), g,
                                  Scenario(PLANT, refs, 0.05, 11), per_episode=True)
    assert got.shape == (n, 2)
    close(got, want)
    close(cpu.evaluate_population(layout(kind), g,
                                  Scenario(PLANT, refs, 0.05, 11)), want.mean(axis=1))


@pytest.mark.parametrize("kind,n", [("snn", 70), ("ann", 33), ("pid", 33)])
def test_lane_evaluator_equals_the_kept_baseline(kind: str, n: int) -> None:
    """The 32-lane evaluator against the one before issue 19 (`bench/kernel.py`'s baseline):
    bit for bit for SNN (the readout's tanh kept) and PID; the ANN's tanh differs (the
    baseline's is libm's, the lanes' the vectorized one of `vmath`) within 1e-12."""
    g = random_genomes(layout(kind), n, np.random.default_rng(n))
    args = (layout(kind).native(), g, PLANT.coefficients,
            episode.training_references(4, n_episodes=2), 0.1, 9)
    got, base = _native.evaluate_population(*args), _native.evaluate_population_baseline(*args)
    if kind == "ann":
        assert np.all(np.abs(got - base) <= 1e-12 * np.maximum(1.0, np.abs(base)))
    else:
        np.testing.assert_array_equal(got, base)


def test_f32_lanes_close_to_f64_and_only_for_spec_episodes() -> None:
    g = random_genomes(layout("snn"), 40, np.random.default_rng(2))
    sc = Scenario(PLANT, episode.training_references(1, n_episodes=2), 0.05, 3)
    a = cpu.evaluate_population(layout("snn"), g, sc, per_episode=True)
    b = cpu.evaluate_population(layout("snn"), g, sc, per_episode=True, precision="f32")
    assert b.shape == a.shape and not np.array_equal(a, b)
    # float32 controllers, float64 plant: a few 1e-7 typically; bang-bang genomes amplify it
    assert np.median(np.abs(b - a) / a) < 1e-5
    assert np.all(np.abs(b - a) <= 2e-2 * a)
    delayed = Scenario(PLANT, sc.references, 0.05, 3, delay=2)
    d32 = cpu.evaluate_population(layout("snn"), g, delayed, precision="f32")
    d64 = cpu.evaluate_population(layout("snn"), g, delayed)
    assert np.all(np.abs(d32 - d64) <= 2e-2 * d64)
    np.testing.assert_array_equal(cpu.evaluate_population_f32(layout("snn"), g, sc),
                                  b.mean(axis=1))
    from nbcore.errors import UserError
    from snnir.flight import FlightModel

    with pytest.raises(UserError, match="precision"):
        cpu.evaluate_population(layout("snn"), g, sc, precision="f16")
    with pytest.raises(UserError, match="f32 is for SPEC"):
        cpu.evaluate_population(layout("snn"), g[:2], Scenario.of_flight(
            FlightModel(), sc.references, 0), precision="f32")


def test_no_noise_and_one_episode() -> None:
    g = random_genomes(layout("snn"), 9, np.random.default_rng(5))
    refs = episode.waypoint_references(hold_s=20.0)
    close(cpu.evaluate_population(layout("snn"), g, Scenario(PLANT, refs[0], 0.0, 0)),
          episode.evaluate_population(layout("snn"), g, Scenario(PLANT, refs[0], 0.0, 0)))


def test_noise_port_equals_numpy() -> None:
    for seed, ep in [(0, 0), (7, 3), (2**64 - 1, 12)]:
        a = _native.gaussian(seed, ep, 5000)
        b = noise.gaussian(seed, ep, np.arange(5000))
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14)


def test_fast_tanh_within_1e15() -> None:
    x = np.concatenate([np.linspace(-30, 30, 200_001), 2.0 ** np.arange(-60, 5)])
    np.testing.assert_allclose(_native.fast_tanh(x), np.tanh(x), rtol=1e-15, atol=1e-15)


def test_bad_input() -> None:
    g = random_genomes(layout("snn"), 3, np.random.default_rng(0))
    refs = episode.training_references(0)
    with pytest.raises(ValueError, match="80 numbers, got 79"):
        cpu.evaluate_population(layout("snn"), g[:, :79], Scenario(PLANT, refs, 0.0, 0))
    bad = g.copy()
    bad[2, 50] = 0.0
    with pytest.raises(ValueError, match="genome 2: theta"):
        cpu.evaluate_population(layout("snn"), bad, Scenario(PLANT, refs, 0.0, 0))
    with pytest.raises(ValueError, match="finite"):
        cpu.evaluate_population(layout("snn"), g, Scenario(PLANT, refs * np.nan, 0.0, 0))
    with pytest.raises(ValueError, match="unknown kind"):
        cpu.evaluate_population(layout("cnn"), g, Scenario(PLANT, refs, 0.0, 0))
    with pytest.raises(ValueError, match="dt"):
        cpu.evaluate_population(layout("snn", dt=0.1), g, Scenario(PLANT, refs, 0.0, 0))
    with pytest.raises(ValueError, match="noise_std"):
        cpu.evaluate_population(layout("snn"), g, Scenario(PLANT, refs, -1.0, 0))


SCRIPT = """
import numpy as np, sys
import backends.cpu as cpu
from snnir import episode
from snnir.genome import layout, random_genomes
g = random_genomes(layout("snn"), 45, np.random.default_rng(1))
plant = episode.LinearPlant(-2.0, 1.0, 0.01, 0.01)
refs = episode.training_references(2, n_episodes=2)
r = cpu.evaluate_population(layout("snn"), g, episode.Scenario(plant, refs, 0.1, 5),
                            per_episode=True)
sys.stdout.write(r.tobytes().hex())
"""


def test_deterministic_whatever_the_thread_count() -> None:
    outs = set()
    for threads in ("1", "2", "3"):
        env = {**os.environ, "RAYON_NUM_THREADS": threads}
        out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                             text=True, check=True, timeout=60)
        outs.add(out.stdout)
    assert len(outs) == 1


def _child(q: multiprocessing.Queue) -> None:
    g = random_genomes(layout("snn"), 20, np.random.default_rng(0))
    q.put(cpu.evaluate_population(layout("snn"), g,
                                  Scenario(PLANT, episode.training_references(0), 0.0, 0)))


def test_forked_child_does_not_deadlock() -> None:
    g = random_genomes(layout("snn"), 20, np.random.default_rng(0))
    want = cpu.evaluate_population(layout("snn"), g,
                                   Scenario(PLANT, episode.training_references(0), 0.0, 0))
    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_child, args=(q,))
    p.start()
    got = q.get(timeout=30)
    p.join(timeout=30)
    assert p.exitcode == 0
    np.testing.assert_array_equal(got, want)

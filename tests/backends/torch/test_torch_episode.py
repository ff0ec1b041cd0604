"""Population episodes on torch against `snnir.episode.evaluate_population`."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PLANT_5HZ
from hypothesis import given, settings
from hypothesis import strategies as st

import snnir
from snnir import episode as E
from snnir.episode import Scenario
from snnir.genome import layout, random_genomes

torch = pytest.importorskip("torch")
import backends.torch as BT  # noqa: E402
from backends.torch.episode import closed_loop  # noqa: E402
from backends.torch.modules import from_genomes  # noqa: E402


@pytest.mark.parametrize("kind", ["snn", "ann", "pid"])
def test_population_equals_numpy(kind: str) -> None:
    g = random_genomes(layout(kind), 40, np.random.default_rng(7))
    refs = E.training_references(3, n_episodes=3, n_setpoints=4, hold_s=10.0)
    a = E.evaluate_population(layout(kind), g, Scenario(PLANT_5HZ, refs, 0.1, 4), per_episode=True)
    b = BT.evaluate_population(layout(kind), g,
                               Scenario(PLANT_5HZ, refs, 0.1, 4), per_episode=True, device="cpu")
    assert b.shape == (40, 3) and b.dtype == np.float64
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
    np.testing.assert_allclose(BT.evaluate_population(layout(kind), g,
                                                      Scenario(PLANT_5HZ, refs, 0.1, 4)),
                               a.mean(axis=1), rtol=0, atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(st.sampled_from(["snn", "ann", "pid"]), st.integers(0, 2**32 - 1),
       st.integers(0, 2**63 - 1), st.floats(0.0, 0.3))
def test_population_equals_numpy_any_seed(kind: str, gseed: int, nseed: int,
                                          std: float) -> None:
    g = random_genomes(layout(kind), 6, np.random.default_rng(gseed))
    refs = E.training_references(gseed, n_episodes=2, n_setpoints=3, hold_s=8.0)
    a = E.evaluate_population(layout(kind), g,
                              Scenario(PLANT_5HZ, refs, std, nseed), per_episode=True)
    b = BT.evaluate_population(layout(kind), g,
                               Scenario(PLANT_5HZ, refs, std, nseed), per_episode=True)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)


def test_chunks_and_batch_do_not_change_a_fitness() -> None:
    g = random_genomes(layout("snn"), 10, np.random.default_rng(1))
    refs = E.training_references(2, n_episodes=2, n_setpoints=3, hold_s=6.0)
    whole = BT.evaluate_population(layout("snn"), g, Scenario(PLANT_5HZ, refs, 0.1, 3))
    chunked = BT.evaluate_population(layout("snn"), g, Scenario(PLANT_5HZ, refs, 0.1, 3), chunk=3)
    single = BT.evaluate_population(layout("snn"), g[4], Scenario(PLANT_5HZ, refs, 0.1, 3))
    np.testing.assert_array_equal(chunked, whole)
    assert single[0] == whole[4]


def test_record_matches_run_episodes() -> None:
    net = snnir.from_genome("snn", random_genomes(layout("snn"), 1, np.random.default_rng(5))[0])
    refs = E.training_references(4, n_setpoints=3, hold_s=6.0)
    ref = E.run_episodes(net, PLANT_5HZ, refs, 0.1, seed=2)
    from snnir.noise import episode_noise

    pop = from_genomes(layout("snn"), snnir.to_genome(net)[None, :])
    with torch.no_grad():
        out = closed_loop(pop, PLANT_5HZ, refs, episode_noise(2, 1, refs.shape[1], 0.1),
                          record=True)
    for key in ("h", "altitude", "u"):
        np.testing.assert_allclose(out[key][0].numpy(), ref[key], rtol=0, atol=1e-9)
    assert out["spikes"].shape == (1, 1, refs.shape[1], 5)


def test_dropout_and_delay_extras() -> None:
    pytest.importorskip("evolve.engines")
    g = random_genomes(layout("pid"), 5, np.random.default_rng(3))
    refs = E.training_references(1, n_episodes=2, n_setpoints=3, hold_s=6.0)
    drop = np.random.default_rng(0).random(refs.shape) < 0.3
    a = E.evaluate_population(layout("pid"), g,
                                    Scenario(PLANT_5HZ, refs, 0.1, 8, dropout=drop))
    b = BT.evaluate_population(layout("pid"), g, Scenario(PLANT_5HZ, refs, 0.1, 8, dropout=drop))
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
    # delay: m_k = h_{k-d} + n_k (h_j = 0 before the start); P controller on h = h + u
    plant = E.LinearPlant(-1.0, 0.0, 1.0, 0.0)
    res = BT.evaluate_population(layout("pid"), [1.0, 0.0, 0.0],
                                 Scenario(plant, np.full((1, 4), 2.0), 0.0, 0, delay=1),
                                 per_episode=True)
    # e: 2, 2 (h_0 seen), 0 (h_1 = 2 seen) ... -> h = 0, 2, 4, 4
    assert res[0, 0] == pytest.approx(np.sqrt((4 + 0 + 4 + 4) / 4))


def test_bad_input() -> None:
    g = random_genomes(layout("snn"), 2, np.random.default_rng(0))
    g[1, 50] = 0.0                               # a theta of 0 (genes 50..54)
    with pytest.raises(ValueError, match="theta"):
        BT.evaluate_population(layout("snn"), g, Scenario(PLANT_5HZ, np.ones((1, 5)), 0.0, 0))
    with pytest.raises(ValueError, match="dt"):
        BT.evaluate_population(layout("pid", dt=0.1), [1.0, 0, 0],
                               Scenario(PLANT_5HZ, np.ones((1, 5)), 0.0, 0))
    with pytest.raises(ValueError, match="genomes have 3"):
        BT.evaluate_population(layout("pid"), [1.0, 0],
                               Scenario(PLANT_5HZ, np.ones((1, 5)), 0.0, 0))


def test_evolve_engine_torch() -> None:
    engines = pytest.importorskip("evolve.engines")
    eng = engines.get_engine("torch")
    g = random_genomes(layout("ann"), 4, np.random.default_rng(2))
    refs = E.training_references(2, n_setpoints=3, hold_s=6.0)
    np.testing.assert_allclose(eng(layout("ann"), g, Scenario(PLANT_5HZ, refs, 0.1, 1)),
                               E.evaluate_population(layout("ann"), g,
                                                     Scenario(PLANT_5HZ, refs, 0.1, 1)),
                               rtol=0, atol=1e-9)

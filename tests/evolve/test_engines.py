"""The evaluator registry and the numpy engine's training extras."""

from __future__ import annotations

import numpy as np
import pytest

from evolve.engines import ENGINES, get_engine, is_available, resolve_name
from evolve.plants import randomized, resolve_plant
from nbcore.errors import UserError
from snnir.episode import LinearPlant, Scenario, evaluate_population, training_references
from snnir.genome import layout, random_genomes


def _genomes(kind, n=6, seed=0):
    return random_genomes(layout(kind), n, np.random.default_rng(seed))


def test_registry():
    assert resolve_name("auto") in ("rust", "numpy")
    assert resolve_name("numpy") == "numpy"
    with pytest.raises(UserError, match="unknown engine"):
        resolve_name("nope")
    assert {"rust", "numpy", "torch"} <= set(ENGINES)
    assert get_engine("numpy").features == {"delay", "dropout", "flight", "effort"}
    if not is_available("torch"):
        with pytest.raises(UserError, match="not available"):
            get_engine("torch")


@pytest.mark.parametrize("kind", ["snn", "ann", "pid"])
def test_extras_off_equal_the_reference(kind):
    plant = resolve_plant(None)
    refs = training_references(3, n_episodes=2)
    g = _genomes(kind)
    ref = evaluate_population(layout(kind), g, Scenario(plant, refs, 0.1, 9))
    none_dropped = evaluate_population(layout(kind), g,
                                       Scenario(plant, refs, 0.1, 9,
                                       dropout=np.zeros(refs.shape, bool)))
    assert np.array_equal(ref, none_dropped)


@pytest.mark.parametrize("kind", ["snn", "ann", "pid"])
def test_delay_and_dropout_change_the_episode(kind):
    plant = resolve_plant(None)
    refs = training_references(3)
    g = _genomes(kind, 4)
    base = evaluate_population(layout(kind), g, Scenario(plant, refs, 0.1, 1))
    delayed = evaluate_population(layout(kind), g, Scenario(plant, refs, 0.1, 1, delay=2))
    mask = np.random.default_rng(0).random(refs.shape) < 0.3
    dropped = evaluate_population(layout(kind), g, Scenario(plant, refs, 0.1, 1, dropout=mask))
    assert not np.array_equal(base, delayed) and not np.array_equal(base, dropped)
    assert np.all(np.isfinite(delayed)) and np.all(np.isfinite(dropped))


def test_delay_semantics_on_one_network():
    """m_k = h_{k-d} + n_k: a PID with only Kp sees the delayed altitude."""
    from snnir.episode import LinearPlant

    plant = LinearPlant(-1.0, 0.0, 0.5, 0.0, 0.2)        # h_{k+1} = h_k + 0.5 u_k
    refs = np.ones((1, 6))
    out = {}
    for d in (0, 1):
        out[d] = evaluate_population(layout("pid"), [[1.0, 0.0, 0.0]],
                                     Scenario(plant, refs, 0.0, 0, delay=d), per_episode=True)[0, 0]
    # d = 0: h = 0, .5, .75, .875, ...; d = 1: h = 0, .5, 1, 1.25, 1.25, 1.125
    h0 = np.array([0, .5, .75, .875, .9375, .96875])
    h1 = np.array([0, .5, 1.0, 1.25, 1.25, 1.125])
    assert out[0] == pytest.approx(np.sqrt(np.mean((1 - h0) ** 2)), abs=1e-15)
    assert out[1] == pytest.approx(np.sqrt(np.mean((1 - h1) ** 2)), abs=1e-15)


def test_rust_engine_matches_numpy():
    if not is_available("rust"):
        pytest.skip("the Rust evaluator is not built")
    plant = resolve_plant(None)
    refs = training_references(4)
    for kind in ("snn", "ann", "pid"):
        g = _genomes(kind, 20)
        a = get_engine("rust")(layout(kind), g, Scenario(plant, refs, 0.1, 2))
        b = get_engine("numpy")(layout(kind), g, Scenario(plant, refs, 0.1, 2))
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def test_every_engine_scores_a_diverging_episode_infinite():
    """SPEC section 5's divergence rule, the same in every engine: an unstable plant drives
    the altitude out of float64 for some genomes; they score +inf, the others stay finite."""
    unstable = LinearPlant(-1.5, 0.0, 1.0, 0.0)       # h_{k+1} = 1.5 h_k + u_k
    refs = np.ones((2, 4000))
    g = np.array([[0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0],   # too weak: diverge
                  [1.0, 0.0, 0.0], [1.2, 0.0, 0.0], [0.9, 0.0, 0.0]])  # hold h near 1
    want = get_engine("numpy")(layout("pid"), g, Scenario(unstable, refs))
    assert np.isinf(want[:3]).all()
    names = ["rust"] if is_available("rust") else []
    names += ["torch"] if is_available("torch") else []
    for name in names:
        got = get_engine(name)(layout("pid"), g, Scenario(unstable, refs))
        np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
        np.testing.assert_allclose(got[~np.isinf(want)], want[~np.isinf(want)], rtol=1e-9)


def test_randomized_plants_are_seeded_and_stable():
    plant = resolve_plant(None)
    a = randomized(plant, 20.0, 5, 4)
    assert a == randomized(plant, 20.0, 5, 4) and len(set(a)) == 4
    assert randomized(plant, 0.0, 5, 2) == [plant, plant]


def test_training_extras_run_and_are_refused_by_engines_without_them(make_config):
    from evolve import run
    from evolve.engines import register_engine

    res = run(make_config(populations=1, generations=2, sensor_delay=1, dropout=0.1,
                          randomize_plant=10.0), progress="none")
    assert np.isfinite(res.fitness)
    register_engine("plain-test", lambda *a, **k: np.zeros(len(a[1])))
    with pytest.raises(UserError, match="does not support --sensor-delay"):
        run(make_config(engine="plain-test", sensor_delay=1), progress="none")


def test_plant_json_is_what_evolution_trains_on(tmp_path, make_config):
    from dataclasses import replace

    from blimp import model
    from evolve import run
    from evolve.plants import plant_dict

    p = replace(model.default_plant(), n1=model.default_plant().n1 * 1.1)
    p.save(tmp_path / "plant.json")
    res = run(make_config(populations=1, generations=1, plant=str(tmp_path / "plant.json")),
              progress="none")
    assert res.settings["plant"] == plant_dict(p.linear())
    assert res.settings["plant"] != plant_dict(resolve_plant(None))

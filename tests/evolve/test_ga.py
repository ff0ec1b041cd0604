"""The generation loop: re-evaluation every generation, hall of fame, final choice."""

from __future__ import annotations

import numpy as np
import pytest

from evolve import run
from evolve.engines import register_engine
from evolve.ga import Evolver, derived_seed
from snnir.episode import Scenario, evaluate_population
from snnir.genome import layout


class Recorder:
    """An engine that records every call and scores with the numpy reference."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, np.ndarray, np.ndarray]] = []

    def __call__(self, lay, genomes, scenario):
        f = evaluate_population(lay, genomes, scenario)
        self.calls.append((scenario.seed, np.array(genomes), f))
        return f


def test_every_individual_is_re_evaluated_every_generation(make_config):
    rec = Recorder()
    register_engine("recorder-a", rec)
    cfg = make_config(populations=2, population=10, generations=8, engine="recorder-a",
                      p_individual=0.2)
    ev = Evolver(cfg)
    states = ev.advance([ev.init_state(p) for p in range(2)], 0)
    rescored = 0
    for gen in range(1, cfg.generations + 1):
        before = states
        rec.calls.clear()
        states = ev.advance(states, gen)
        (seed, evaluated, _), = rec.calls         # one call per generation, all populations
        assert len(np.unique(evaluated, axis=0)) == len(evaluated)   # each genome once
        for old, st in zip(before, states):
            assert st.generation == gen and st.genomes.shape == (cfg.population, 3)
            # every individual, mutated or not, has its score on THIS generation's episode
            fresh = evaluate_population(layout("pid"), st.genomes, ev.scenario(gen))
            assert np.array_equal(st.fitness, fresh)
            for i, row in enumerate(st.genomes):
                same = np.flatnonzero((old.genomes == row).all(axis=1))
                if same.size:                    # a survivor: scored again, not kept
                    rescored += 1
                    assert st.fitness[i] != old.fitness[same[0]]
            assert st.logbook[-1]["nevals"] == cfg.population
            assert st.logbook[-1]["min"] == st.fitness.min()
    assert rescored > 0
    # a new episode every generation, all drawn from the run seed
    assert len({ev.episode(g)[1] for g in range(cfg.generations + 1)}) == cfg.generations + 1
    assert Evolver(cfg).episode(3)[1] == ev.episode(3)[1]


def test_hall_of_fame_holds_the_best_across_generations(make_config):
    rec = Recorder()
    register_engine("recorder-b", rec)
    cfg = make_config(populations=1, population=10, generations=10, engine="recorder-b")
    ev = Evolver(cfg)
    states = [ev.init_state(0)]
    training = []
    for gen in range(cfg.generations + 1):
        states = ev.advance(states, gen)
        training.append((gen, states[0].genomes, states[0].fitness))
    res = run(cfg, progress="none")
    assert np.array_equal(res.finals[0].genomes[cfg.hof_size:], states[0].genomes)
    from deap import tools
    from deap_kit import make_individual

    ref = tools.HallOfFame(cfg.hof_size, similar=np.array_equal)
    for _, g, f in training:                 # DEAP's own hall of fame over every generation
        ref.update([make_individual(a, b) for a, b in zip(g, f)])
    fin = res.finals[0]
    hof_g, hof_f = fin.genomes[: fin.n_hof], fin.train_fitness[: fin.n_hof]
    assert fin.n_hof == cfg.hof_size
    assert np.all(np.diff(hof_f) >= 0)
    assert len({r.tobytes() for r in hof_g}) == cfg.hof_size
    assert np.array_equal(hof_g, np.array([np.asarray(i) for i in ref]))
    assert hof_f.tolist() == [i.fitness.values[0] for i in ref]
    # across generations: never worse than the best of any single generation but the first
    # score of a genome it holds is kept (DEAP's similar= rule), hence <= not ==
    all_f = np.concatenate([f for _, _, f in training])
    assert hof_f[0] <= min(f.min() for _, _, f in training[:1])
    assert hof_f[0] >= all_f.min()
    assert [r["hof"] for r in res.logbook][-1] == hof_f[0]


def test_result_is_the_lowest_final_mean_across_populations(make_config):
    cfg = make_config(populations=3)
    res = run(cfg, progress="none")
    best = min(float(f.final_fitness.min()) for f in res.finals)
    assert res.fitness == best == res.best_net.meta["fitness"]
    assert all(f.genomes.shape[0] == cfg.hof_size + cfg.population for f in res.finals)
    # the final fitness is the mean RMSAE over 5 new episodes, re-computed independently
    ev = Evolver(cfg)
    refs, noise_seed = ev.final_references()
    assert refs.shape[0] == 5
    assert set(map(tuple, refs[:, ::75].round(9))) .isdisjoint(
        tuple(ev.episode(g)[0][0, ::75].round(9)) for g in range(cfg.generations + 1))
    again = evaluate_population(layout("pid"), res.genome[None],
                                Scenario(ev.plant, refs, cfg.noise, noise_seed))
    assert again[0] == res.fitness


def test_populations_are_independent_and_seeded(make_config):
    a = run(make_config(populations=2), progress="none")
    b = run(make_config(populations=3), progress="none")
    for fa, fb in zip(a.finals, b.finals):       # population 0 and 1 do not depend on P
        assert np.array_equal(fa.genomes, fb.genomes)
    c = run(make_config(seed=8), progress="none")
    assert not np.array_equal(a.finals[0].genomes, c.finals[0].genomes)


def test_derived_seeds_are_distinct():
    seeds = {derived_seed(1, k, g) for k in range(1, 7) for g in range(300)}
    assert len(seeds) == 6 * 300


@pytest.mark.parametrize("kind", ["snn", "ann"])
def test_networks_evolve(make_config, kind):
    res = run(make_config(controller=kind, populations=1, population=16, generations=3),
              progress="none")
    assert res.best_net.kind == kind and np.isfinite(res.fitness)
    lo = res.finals[0].genomes
    assert lo.shape[1] == {"snn": 80, "ann": 17}[kind]


@pytest.mark.parametrize("engine", ["numpy", "rust"])
def test_scoring_distinct_genomes_once_equals_scoring_each(make_config, engine):
    from evolve.engines import is_available

    if not is_available(engine):
        pytest.skip(f"engine {engine} not available")
    ev = Evolver(make_config(controller="snn", engine=engine))
    rng = np.random.default_rng(0)
    base = ev.toolbox.init(rng, 6)
    pops = [base[rng.integers(0, 6, 9)], base[rng.integers(0, 6, 7)]]   # duplicates inside
    many = ev.evaluate_many(pops, 3)                                   # and across
    for pop, f in zip(pops, many):
        assert np.array_equal(f, ev.evaluate(pop, 3))

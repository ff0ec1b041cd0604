"""The generation loop's batched operators and genome labels: the bits of one population at a
time (`select_tournament`, `mutate_uniform`, `statistics`, `hof_update`, `distinct_rows`,
`evaluate_many`), the same generator states, and the same evaluator calls."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evolve import ga
from evolve.toolbox import (
    HallOfFame,
    hof_to_arrays,
    hof_update,
    hof_update_many,
    mutate_populations,
    mutate_uniform,
    mutation_draws,
    select_tournament,
    select_tournaments,
    statistics,
    statistics_rows,
)
from snnir.genome import layout


def _rngs(seed: int, m: int, used: int) -> list[np.random.Generator]:
    """m generators, each after `used` small integers (an odd count leaves half a word
    buffered in the bit generator's state)."""
    out = []
    for i in range(m):
        rng = np.random.default_rng(seed + i)
        rng.integers(0, 7, used)
        out.append(rng)
    return out


def _states(rngs: list[np.random.Generator]) -> list[dict]:
    return [r.bit_generator.state for r in rngs]


def _genomes(lay, rng: np.random.Generator, shape: tuple[int, ...], special: bool
             ) -> np.ndarray:
    """Genomes in the domains; with `special` also at the bounds, outside them, 0.0, -0.0
    and NaN."""
    g = rng.uniform(lay.low, lay.high, shape + (lay.size,))
    if special:
        pick = rng.integers(0, 7, g.shape)
        g = np.where(pick == 0, lay.low, g)
        g = np.where(pick == 1, lay.high, g)
        g = np.where(pick == 2, lay.high + 1.0, g)
        g = np.where(pick == 3, 0.0, g)
        g = np.where(pick == 4, -0.0, g)
        g[..., 0] = np.where(rng.random(shape) < 0.05, np.nan, g[..., 0])
    return g


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32), m=st.integers(1, 5), n=st.integers(1, 40),
       k=st.integers(1, 40), size=st.integers(1, 5), used=st.integers(0, 3),
       levels=st.sampled_from([2, 1000]))
def test_select_tournaments_is_select_tournament_per_population(seed, m, n, k, size, used,
                                                               levels):
    rng = np.random.default_rng(seed)
    fit = np.floor(rng.random((m, n)) * levels)              # ties
    fit[rng.random((m, n)) < 0.1] = np.inf
    fit[rng.random((m, n)) < 0.05] = np.nan
    a, b = _rngs(seed, m, used), _rngs(seed, m, used)
    got = select_tournaments(fit, a, k, size)
    want = np.concatenate([select_tournament(fit[i], b[i], k, size) + i * n for i in range(m)])
    assert got.tolist() == want.tolist()
    assert _states(a) == _states(b)


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(["snn", "ann", "pid"]), seed=st.integers(0, 2**32),
       m=st.integers(1, 5), n=st.integers(1, 60), used=st.integers(0, 3),
       p_ind=st.sampled_from([0.0, 0.4, 1.0]), p_gene=st.sampled_from([0.0, 0.6, 1.0]),
       special=st.booleans(), buffer=st.booleans())
def test_batched_mutation_is_mutate_uniform_per_population(kind, seed, m, n, used, p_ind,
                                                          p_gene, special, buffer):
    lay = layout(kind)
    low, high, hw = lay.low, lay.high, lay.mutation
    g = _genomes(lay, np.random.default_rng(seed + 99), (m, n), special)
    ref = _rngs(seed, m, used)
    want = [mutate_uniform(g[i], r, low, high, hw, p_ind, p_gene) for i, r in enumerate(ref)]
    a = _rngs(seed, m, used)
    out, mutated = mutate_populations(g, a, low, high, hw, p_ind, p_gene)
    assert out.tobytes() == np.stack([w[0] for w in want]).tobytes()
    assert np.array_equal(mutated, np.stack([w[1] for w in want]))
    assert _states(a) == _states(ref)
    b = _rngs(seed, m, used)
    buf = np.full((m, n + 2 * n * lay.size), np.nan) if buffer else None
    d = mutation_draws(g, b, low, high, hw, p_ind, p_gene, buffer=buf)
    after = g.copy()
    after[d.pop, d.row] = d.after
    assert after.tobytes() == out.tobytes()
    assert d.before.tobytes() == g[d.pop, d.row].tobytes()
    assert np.array_equal(np.flatnonzero(mutated), np.flatnonzero(
        np.isin(np.arange(m * n), (d.pop * n + d.row)[d.genes.any(axis=1)])))
    assert _states(b) == _states(ref)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32), m=st.integers(1, 6), n=st.integers(1, 600),
       n_inf=st.integers(0, 3))
def test_statistics_rows_are_statistics_per_row(seed, m, n, n_inf):
    f = np.random.default_rng(seed).lognormal(0.0, 2.0, (m, n))
    f[:, :min(n_inf, n)] = np.inf
    with np.errstate(invalid="ignore", over="ignore"):
        assert repr(statistics_rows(f)) == repr([statistics(row) for row in f])


def _pool(seed: int, n: int, p: int, distinct: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pool = rng.normal(size=(distinct, p))
    pool[0, 0] = -0.0                                # -0.0 and 0.0 are different genomes
    if distinct > 1:
        pool[1] = pool[0]
        pool[1, 0] = 0.0
    return pool[rng.integers(0, distinct, n)]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32), n=st.integers(0, 200), p=st.integers(1, 20),
       distinct=st.integers(1, 12), split=st.sampled_from([0.0, 0.3, 1.0]),
       collide=st.booleans())
def test_distinct_labelled_is_distinct_rows(seed, n, p, distinct, split, collide):
    """Whatever exact labels rows carry (equal rows may be labelled apart), and also when
    every hash collides: `distinct_rows`' result, and labels equal for all equal rows."""
    a = _pool(seed, n, p, distinct)
    _, classes = ga.distinct_rows(a)
    rng = np.random.default_rng(seed + 1)
    labels = np.where(rng.random(n) < split, 1000 + np.arange(n), classes)   # apart
    bits = np.ascontiguousarray(a).view(np.uint64)
    hashes = np.zeros(n, dtype=np.uint64) if collide else ga.row_hash(bits)
    first, inverse, merged = ga.distinct_labelled(a, labels, hashes)
    want_first, want_inverse = ga.distinct_rows(a)
    assert first.tolist() == want_first.tolist() and inverse.tolist() == want_inverse.tolist()
    assert np.array_equal(merged[first][want_inverse], merged)
    assert len(set(merged.tolist())) == len(want_first)


def _hof_case(seed: int, m: int, batch: int, special: bool):
    lay = layout("pid")
    rng = np.random.default_rng(seed)
    pool = _genomes(lay, rng, (6,), special)
    for _ in range(10):
        g = pool[rng.integers(0, 6, (m, batch))]                 # duplicates
        f = np.floor(rng.uniform(0, 1, (m, batch)) * 4) / 4      # ties
        f[rng.uniform(size=(m, batch)) < 0.1] = np.inf
        yield g, f


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32), size=st.integers(1, 6), m=st.integers(1, 4),
       batch=st.integers(1, 15), special=st.booleans())
def test_hof_update_many_is_hof_update_per_population(seed, size, m, batch, special):
    """With 0.0, -0.0 (equal values: one member) and NaN (equal to nothing) genes too."""
    ours = [HallOfFame(size) for _ in range(m)]
    ref = [HallOfFame(size) for _ in range(m)]
    for g, f in _hof_case(seed, m, batch, special):
        hof_update_many(ours, g, f)
        for h, gi, fi in zip(ref, g, f):
            hof_update(h, gi, fi)
        for a, b in zip(ours, ref):
            ga_, fa = hof_to_arrays(a, 3)
            gb, fb = hof_to_arrays(b, 3)
            assert ga_.tobytes() == gb.tobytes() and np.array_equal(fa, fb) and a.keys == b.keys


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32), size=st.integers(1, 6), batch=st.integers(1, 25))
def test_hall_of_fame_with_zeros_and_nan_equals_deap(seed, size, batch):
    from deap import tools
    from deap_kit import make_individual

    ours, ref = HallOfFame(size), tools.HallOfFame(size, similar=np.array_equal)
    for g, f in _hof_case(seed, 1, batch, True):
        hof_update(ours, g[0], f[0])
        ref.update([make_individual(a, b) for a, b in zip(g[0], f[0])])
        ga_, fa = hof_to_arrays(ours, 3)
        gb = np.array([np.asarray(i) for i in ref])
        fb = np.array([i.fitness.values[0] for i in ref])
        assert ga_.tobytes() == gb.tobytes() and np.array_equal(fa, fb)


# ----------------------------------------------------------------------- the whole loop


def plain_advance(ev: ga.Evolver, states: list[ga.PopState], until: int) -> list[ga.PopState]:
    """The generation loop one population at a time (the code before the batched one)."""
    tb = ev.toolbox
    work = [ga._Live.resume(st, tb) for st in states]
    gen = min(st.generation for st in states) + 1
    while gen <= until:
        active = [w for w in work if w.state.generation < gen]
        offspring = []
        for w in active:
            genomes = w.genomes
            if gen > 0:
                genomes, _ = tb.mutate(genomes[tb.select(w.fitness, w.rng)], w.rng)
            offspring.append(genomes)
        for w, genomes, fitness in zip(active, offspring, ev.evaluate_many(offspring, gen)):
            hof_update(w.hof, genomes, fitness)
            with np.errstate(invalid="ignore", over="ignore"):
                rec = tb.statistics(fitness)
            w.log.append({"gen": gen, "pop": w.state.index, "nevals": int(fitness.shape[0]),
                          **rec, "hof": w.hof.fitness[0],
                          "diverged": int(np.count_nonzero(np.isinf(fitness)))})
            w.genomes, w.fitness = genomes, fitness
        gen += 1
    return [w.snapshot(until, ev.layout.size) for w in work]


class Calls:
    """An engine recording the genomes of every call (the numpy reference scores them)."""

    def __init__(self) -> None:
        self.calls: list[bytes] = []

    def __call__(self, lay, genomes, scenario):
        from snnir.episode import evaluate_population

        self.calls.append(np.ascontiguousarray(genomes).tobytes())
        return evaluate_population(lay, genomes, scenario)


@pytest.mark.parametrize("case", ["random", "crowded", "sizes"])
def test_advance_is_the_plain_loop(make_config, case):
    """Several generations in one `advance` call give the plain loop's genomes, fitness,
    halls of fame, logbooks and generator states, from the same evaluator calls (the same
    distinct genomes, in the same order). `crowded`: every population starts from a few
    genomes at the bounds (copies across populations, mutants clamped back onto their
    parents and onto each other); `sizes`: populations of different sizes."""
    from evolve.engines import register_engine

    engine = f"calls-{case}"
    calls = Calls()
    register_engine(engine, calls)
    cfg = make_config(populations=3, population=10, generations=9, engine=engine,
                      p_gene=0.3 if case == "crowded" else 0.6)
    ev = ga.Evolver(cfg)
    states = [ev.init_state(p) for p in range(cfg.populations)]
    lay = ev.layout
    if case == "crowded":
        few = np.array([lay.low, lay.high, np.where(np.arange(lay.size) % 2, lay.low, lay.high)])
        states = [dataclasses.replace(s, genomes=few[np.arange(cfg.population) % 3])
                  for s in states]
    if case == "sizes":
        states[1] = dataclasses.replace(states[1], genomes=states[1].genomes[:7],
                                        fitness=states[1].fitness[:7])
    runs = {}
    for name, fn in (("plain", plain_advance), ("batched", ev.advance)):
        calls.calls.clear()
        out = fn(ev, states, 4) if name == "plain" else fn(states, 4)
        out = plain_advance(ev, out, 9) if name == "plain" else ev.advance(out, 9)
        runs[name] = (out, list(calls.calls))
    (plain, plain_calls), (ours, our_calls) = runs["plain"], runs["batched"]
    assert our_calls == plain_calls
    for a, b in zip(plain, ours):
        assert a.genomes.tobytes() == b.genomes.tobytes()
        assert a.fitness.tobytes() == b.fitness.tobytes()
        assert a.hof_genomes.tobytes() == b.hof_genomes.tobytes()
        assert a.hof_fitness.tobytes() == b.hof_fitness.tobytes()
        assert a.rng_state == b.rng_state and a.generation == b.generation
        assert repr(a.logbook) == repr(b.logbook)

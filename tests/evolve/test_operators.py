"""Selection and mutation: DEAP's semantics, vectorized."""

from __future__ import annotations

import numpy as np
import pytest
from deap_kit import make_individual
from hypothesis import given, settings
from hypothesis import strategies as st

from evolve.toolbox import (
    build_toolbox,
    hof_from_arrays,
    hof_to_arrays,
    hof_update,
    mutate_uniform,
    select_tournament,
)
from snnir.genome import layout


def _mid(lay, n):
    return np.tile((lay.low + lay.high) / 2, (n, 1))


@pytest.mark.parametrize("kind", ["snn", "ann", "pid"])
def test_mutation_rates(kind):
    lay = layout(kind)
    n = 20000
    g = _mid(lay, n)
    out, mutated = mutate_uniform(g, np.random.default_rng(1), lay.low, lay.high, lay.mutation,
                                  0.4, 0.6)
    changed = out != g
    ind = changed.any(axis=1)
    # individuals: P(mutated and >= 1 gene) = 0.4 (1 - 0.4^P); 5 sigma bounds
    p_ind = 0.4 * (1 - 0.4 ** lay.size)
    assert abs(ind.mean() - p_ind) < 5 * np.sqrt(p_ind * (1 - p_ind) / n)
    assert np.array_equal(ind, mutated)
    # genes of mutated individuals: 0.6 (conditioned on at least one, negligible for P >= 17)
    genes = changed[ind]
    p_gene = 0.6 / (1 - 0.4 ** lay.size)
    assert abs(genes.mean() - p_gene) < 5 * np.sqrt(p_gene * (1 - p_gene) / genes.size)


def test_mutation_is_uniform_with_the_layout_half_widths():
    lay = layout("snn")
    g = _mid(lay, 20000)
    out, _ = mutate_uniform(g, np.random.default_rng(2), lay.low - 100, lay.high + 100,
                            lay.mutation, 1.0, 1.0)
    delta = out - g
    m = lay.mutation
    assert np.all(np.abs(delta) <= m)
    assert np.all(delta.max(axis=0) > 0.99 * m) and np.all(delta.min(axis=0) < -0.99 * m)
    # uniform: the variance of U(-m, m) is m^2 / 3
    assert np.allclose(delta.var(axis=0), m ** 2 / 3, rtol=0.06)


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(["snn", "ann", "pid"]), seed=st.integers(0, 2**32),
       at=st.sampled_from(["low", "high", "random"]))
def test_mutation_clamps_and_leaves_the_rest(kind, seed, at):
    lay = layout(kind)
    rng = np.random.default_rng(seed)
    n = 50
    g = {"low": np.tile(lay.low, (n, 1)), "high": np.tile(lay.high, (n, 1)),
         "random": rng.uniform(lay.low, lay.high, (n, lay.size))}[at]
    out, mutated = mutate_uniform(g, rng, lay.low, lay.high, lay.mutation, 0.4, 0.6)
    assert np.all(out >= lay.low) and np.all(out <= lay.high)
    assert np.array_equal(out[~mutated], g[~mutated])
    assert np.all(np.abs(out - g) <= lay.mutation + 1e-12)


def test_tournament_matches_deap_selTournament(monkeypatch):
    from deap import tools
    from deap.tools import selection

    rng = np.random.default_rng(3)
    n, m = 40, 4
    fit = rng.integers(0, 6, n).astype(float)     # many ties
    probe = np.random.default_rng(11)
    aspirants = np.random.default_rng(11).integers(0, n, size=(n, m))
    ours = select_tournament(fit, probe, n, m)
    pop = [make_individual(np.array([float(i)]), fit[i]) for i in range(n)]
    rows = iter(aspirants)
    monkeypatch.setattr(selection, "selRandom", lambda inds, k: [inds[j] for j in next(rows)])
    theirs = tools.selTournament(pop, n, tournsize=m)
    assert [int(ind[0]) for ind in theirs] == ours.tolist()


def test_tournament_selection_pressure():
    n, m, k = 100, 4, 200000
    fit = np.arange(n, dtype=float)
    win = select_tournament(fit, np.random.default_rng(4), k, m)
    p_best = 1 - (1 - 1 / n) ** m
    assert abs((win == 0).mean() - p_best) < 5 * np.sqrt(p_best / k)
    # the worst can only win a tournament of itself only
    assert abs((win == n - 1).mean() - (1 / n) ** m) < 1e-4


def _deap_arrays(hof):
    if len(hof) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    return (np.array([np.asarray(i) for i in hof]),
            np.array([i.fitness.values[0] for i in hof]))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32), size=st.integers(1, 6), batch=st.integers(1, 25),
       pool=st.integers(1, 10), levels=st.sampled_from([2, 5, 1000]))
def test_hof_update_equals_deap_on_the_whole_population(seed, size, batch, pool, levels):
    """Our hall of fame on arrays holds what DEAP's `HallOfFame(k, similar=array_equal)`
    holds after every update: duplicates, ties (few fitness levels), +inf, every size."""
    from deap import tools

    from evolve.config import EvolveConfig

    lay = layout("pid")
    tb = build_toolbox(EvolveConfig(controller="pid", hof_size=size), lay)
    rng = np.random.default_rng(seed)
    ours, ref = tb.hall_of_fame(), tools.HallOfFame(size, similar=np.array_equal)
    genomes = rng.uniform(lay.low, lay.high, (pool, 3))
    for _ in range(12):
        g = genomes[rng.integers(0, pool, batch)]             # duplicates
        f = np.floor(rng.uniform(0, 1, batch) * levels) / levels   # ties
        f[rng.uniform(size=batch) < 0.1] = np.inf             # diverged
        hof_update(ours, g, f)
        ref.update([make_individual(a, b) for a, b in zip(g, f)])
        ga, fa = hof_to_arrays(ours, 3)
        gb, fb = _deap_arrays(ref)
        assert np.array_equal(ga, gb) and np.array_equal(fa, fb)
        assert ours.keys == [k.values[0] * -1.0 for k in ref.keys]
        back = hof_from_arrays(tb, ga, fa)
        gc, fc = hof_to_arrays(back, 3)
        assert np.array_equal(ga, gc) and np.array_equal(fa, fc) and back.keys == ours.keys


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32), n=st.integers(1, 400), n_inf=st.integers(0, 3))
def test_statistics_are_deaps_to_the_bit(seed, n, n_inf):
    from deap import tools

    from evolve.toolbox import statistics

    f = np.random.default_rng(seed).lognormal(0.0, 2.0, n)
    f[:min(n_inf, n)] = np.inf
    ref = tools.Statistics()
    for name, fn in (("min", np.min), ("mean", np.mean), ("std", np.std), ("max", np.max)):
        ref.register(name, fn)
    with np.errstate(invalid="ignore", over="ignore"):
        want = {k: float(v) for k, v in ref.compile(f).items()}
        got = statistics(f)
    assert repr(got) == repr(want)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32), n=st.integers(0, 300), p=st.integers(1, 40),
       distinct=st.integers(1, 20), collide=st.booleans())
def test_distinct_rows_are_exact_and_in_order(seed, n, p, distinct, collide):
    """`distinct_rows` gives np.unique's rows in order of first appearance, also when every
    hash collides (then the bitwise check sorts them out)."""
    import evolve.ga as ga

    rng = np.random.default_rng(seed)
    pool = rng.normal(size=(distinct, p))
    pool[0, 0] = -0.0                                # -0.0 and 0.0 are different genomes
    if distinct > 1:
        pool[1] = pool[0]
        pool[1, 0] = 0.0
    a = pool[rng.integers(0, distinct, n)]
    with pytest.MonkeyPatch.context() as m:
        if collide:
            m.setattr(ga, "row_hash", lambda bits: np.zeros(bits.shape[0], dtype=np.uint64))
        first, inverse = ga.distinct_rows(a)
    keys = np.ascontiguousarray(a).view(np.dtype((np.void, 8 * p))).ravel()
    _, want_first = np.unique(keys, return_index=True)
    assert first.tolist() == sorted(want_first.tolist())
    assert a[first][inverse].tobytes() == a.tobytes()


@settings(max_examples=30, deadline=None)
@given(kind=st.sampled_from(["snn", "ann", "pid"]), seed=st.integers(0, 2**32),
       n=st.integers(1, 120), p_ind=st.sampled_from([0.4, 1.0]))
def test_mutation_is_the_three_draw_form_to_the_bit(kind, seed, n, p_ind):
    """One draw of N + 2 N P doubles is `random(N)`, `random((N, P))`, `uniform(-1, 1, (N, P))`
    one after the other, and min/max is np.clip: the same genomes, the same generator state."""
    lay = layout(kind)
    r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
    g = np.random.default_rng(seed + 1).uniform(lay.low, lay.high, (n, lay.size))
    out, mutated = mutate_uniform(g, r1, lay.low, lay.high, lay.mutation, p_ind, 0.6)
    ind = r2.random(n) < p_ind
    gene = r2.random((n, lay.size)) < 0.6
    delta = r2.uniform(-1.0, 1.0, size=(n, lay.size)) * lay.mutation
    mask = ind[:, None] & gene
    want = np.where(mask, np.clip(g + delta, lay.low, lay.high), g)
    assert out.tobytes() == want.tobytes()
    assert np.array_equal(mutated, ind & mask.any(axis=1))
    assert r1.bit_generator.state == r2.bit_generator.state

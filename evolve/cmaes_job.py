"""`--optimizer cmaes`: one CMA-ES search per seed (`evolve.cmaes`, IPOP restarts) on the run's
batched evaluator, its checkpoint, and its guarded final choice.

    budget      --generations x --population evaluations (--population: lambda of the first
                run; IPOP doubles it at each restart, so later iterations take more of it)
    iteration i the candidates are scored on generation i's training episodes (the GA's
                stream (1, i): --train-episodes fresh episodes every iteration)
    final       the last run's mean, the best sample ever and the start (for --init template or
                FILE) are re-scored on the --final-episodes held-out episodes; the lowest wins,
                so a search that does not beat its start keeps the start (the guard)
    space       what is searched (`evolve.space`, `--space`): the genome in its domains, or
                the template's gains in their boxes (each candidate built as the template)

Randomness: the search's generator is seeded with stream (2, 0) of the run seed, the
episodes as in `evolve.ga`. A checkpoint (`evolve.checkpoint.save_search`) holds the search
state (mean, sigma, C, paths, counters, restart index, generator state) as JSON + npz, so a
resumed run equals an uninterrupted one bit for bit.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from evolve.ga import POPULATION, Evolver, FinalResult, derived_seed

LABELS = ("mean", "best_sample", "start")


def search_config(config: Any, evolver: Evolver) -> Any:
    from evolve.cmaes import CMAConfig

    return CMAConfig(sigma0=float(config.sigma0), lam=config.population,
                     budget=max(1, config.generations * config.population), restarts="ipop",
                     tolx=1e-4, tolfun=1e-5, seed=derived_seed(config.seed, POPULATION, 0))


def start(config: Any, evolver: Evolver) -> Any:
    """A fresh search: its mean is the start in the space's normalized coordinates (random: a
    uniform draw of stream (2, 0); the gains space: the template's default gains)."""
    from evolve.cmaes import Restarts
    from evolve.space import GainSpace, space_of
    from evolve.starts import start_genome

    space = space_of(config, evolver.layout)
    if isinstance(space, GainSpace):
        x0 = space.encode_gains({})
    else:
        g = start_genome(config, evolver.layout)
        if g is None:
            rng = np.random.Generator(np.random.PCG64(derived_seed(config.seed, POPULATION, 1)))
            x0 = rng.random(space.size)
        else:
            x0 = space.encode(g)
    search = Restarts.start(search_config(config, evolver), x0)
    if config.generations == 0:       # no search: the final choice among the start alone
        search.stopped = "budget"
    return search


def advance(search: Any, evolver: Evolver, iteration: int, until: int,
            logbook: list[dict[str, Any]],
            on_iteration: Callable[[int, list[dict[str, Any]]], None] | None = None) -> int:
    """Iterate the search from `iteration` to `until` (exclusive) or its end; returns the
    next iteration index. Appends one logbook record per iteration."""
    from evolve.space import space_of

    space = space_of(evolver.config, evolver.layout)
    it = iteration
    while it < until and search.stopped is None:
        scores: list[np.ndarray] = []

        def evaluate(x: np.ndarray, _evals: int, it: int = it,
                     scores: list[np.ndarray] = scores) -> np.ndarray:
            f = evolver.evaluate(space.decode(x), it)
            scores.append(f)
            return f

        search.step(evaluate)
        f = scores[-1]
        fin = f[np.isfinite(f)]
        rec = {"gen": it, "pop": 0, "nevals": int(f.shape[0]),
               "min": float(f.min()), "mean": float(fin.mean()) if fin.size else np.inf,
               "std": float(fin.std()) if fin.size else 0.0, "max": float(f.max()),
               "hof": float(search.best_f), "diverged": int(np.isinf(f).sum())}
        logbook.append(rec)
        if on_iteration is not None:
            on_iteration(it, [rec])
        it += 1
    return it


def finalize(search: Any, config: Any, evolver: Evolver) -> FinalResult:
    """The guarded final choice among the run's mean, best sample and start."""
    from evolve.space import space_of

    space = space_of(config, evolver.layout)
    xs = [search.run.mean]
    labels = [LABELS[0]]
    if search.best_x is not None:
        xs.append(search.best_x)
        labels.append(LABELS[1])
    if config.init != "random":
        xs.append(search.x0)
        labels.append(LABELS[2])
    genomes = np.vstack([space.decode(x) for x in xs])
    train = np.full(genomes.shape[0], np.nan)
    if search.best_x is not None:
        train[1] = search.best_f
    return FinalResult(0, genomes, train, evolver.final_scores(genomes), 0, labels,
                       [space.describe(x) for x in xs])

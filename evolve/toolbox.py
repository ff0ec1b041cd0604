"""The DEAP toolbox of a run: creator classes (created once), operators, hall of fame, stats.

A population is one numpy array `genomes[N, P]` with its fitness `fitness[N]` (mean RMSAE,
lower is better): selection and mutation are one vectorized call per generation instead of N
Python calls on list individuals (DEAP's own loop costs 4.6 ms per generation of 100 here,
more than the whole batched evaluation). The operators keep DEAP's semantics exactly:

- `select`: `tools.selTournament(pop, k=N, tournsize=M)`: N tournaments, each of M aspirants
  drawn uniformly with replacement, the best (first one on ties) wins;
- `mutate`: each individual with probability p_individual, then each of its genes with
  probability p_gene, gets `+U(-m, m)` (m from `snnir.genome`), clamped to [low, high];
  no crossover (the paper's mutation-only procedure);
- the hall of fame is DEAP's `tools.HallOfFame(k, similar=numpy.array_equal)` over
  `creator.NeuroblimpIndividual` (a numpy-array individual); only individuals that could
  enter it are wrapped (its `update` skips the others anyway), so the result is DEAP's;
- statistics are DEAP's `tools.Statistics` over the fitness vector, recorded in a
  `tools.Logbook`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nbcore.errors import require

FITNESS = "NeuroblimpFitnessMin"
INDIVIDUAL = "NeuroblimpIndividual"


def ensure_creator() -> Any:
    """Create the DEAP creator classes once per process (creator is global)."""
    deap = require("deap", "evolve")
    from deap import base, creator

    if not hasattr(creator, FITNESS):
        creator.create(FITNESS, base.Fitness, weights=(-1.0,))
    if not hasattr(creator, INDIVIDUAL):
        creator.create(INDIVIDUAL, np.ndarray, fitness=getattr(creator, FITNESS))
    return deap


def select_tournament(fitness: np.ndarray, rng: np.random.Generator, k: int,
                      tournsize: int) -> np.ndarray:
    """Indices of the k winners of `selTournament` (lower fitness wins; first on ties)."""
    n = fitness.shape[0]
    aspirants = rng.integers(0, n, size=(k, tournsize))
    return aspirants[np.arange(k), np.argmin(fitness[aspirants], axis=1)]


def mutate_uniform(genomes: np.ndarray, rng: np.random.Generator, low: np.ndarray,
                   high: np.ndarray, half_width: np.ndarray, p_individual: float,
                   p_gene: float) -> tuple[np.ndarray, np.ndarray]:
    """Mutated copy of `genomes[N, P]` and the mask of the mutated individuals [N].

    Always draws the same amount of randomness (N + 2 N P numbers), so the stream does not
    depend on which individuals were mutated."""
    n, p = genomes.shape
    ind = rng.random(n) < p_individual
    gene = rng.random((n, p)) < p_gene
    delta = rng.uniform(-1.0, 1.0, size=(n, p)) * half_width
    mask = ind[:, None] & gene
    out = np.where(mask, np.clip(genomes + delta, low, high), genomes)
    return out, ind & mask.any(axis=1)


def build_toolbox(config: Any, layout: Any) -> Any:
    """The toolbox of a run: `init`, `select`, `mutate`, `hall_of_fame`, `statistics`,
    `logbook`, `individual` (evaluation is the engine's, see `evolve.ga`)."""
    ensure_creator()
    from deap import base, creator, tools

    low, high, half = layout.low, layout.high, layout.mutation
    tb = base.Toolbox()
    tb.register("init", lambda rng, n: rng.uniform(low, high, size=(n, layout.size)))
    tb.register("select", select_tournament, k=config.population, tournsize=config.tournament)
    tb.register("mutate", mutate_uniform, low=low, high=high, half_width=half,
                p_individual=config.p_individual, p_gene=config.p_gene)
    tb.register("hall_of_fame", tools.HallOfFame, config.hof_size, similar=np.array_equal)
    tb.register("individual", make_individual)
    stats = tools.Statistics()
    stats.register("min", np.min)
    stats.register("mean", np.mean)
    stats.register("std", np.std)
    stats.register("max", np.max)
    tb.statistics = stats
    tb.register("logbook", tools.Logbook)
    tb.creator = creator
    return tb


def make_individual(genome: np.ndarray, fitness: float) -> Any:
    """A `creator.NeuroblimpIndividual` (numpy array) with its fitness set."""
    from deap import creator

    if not hasattr(creator, INDIVIDUAL):
        ensure_creator()
    ind = np.array(genome, dtype=np.float64).view(getattr(creator, INDIVIDUAL))
    ind.fitness = getattr(creator, FITNESS)((float(fitness),))
    return ind


def hof_update(hof: Any, genomes: np.ndarray, fitness: np.ndarray) -> None:
    """`hof.update(population)` over the individuals that can enter, in population order."""
    if len(hof) >= hof.maxsize:
        worst = hof[-1].fitness.values[0]
        idx = np.flatnonzero(fitness < worst)
    else:
        idx = np.arange(fitness.shape[0])
    if idx.size:
        hof.update([make_individual(genomes[i], fitness[i]) for i in idx])


def hof_from_arrays(tb: Any, genomes: np.ndarray, fitness: np.ndarray) -> Any:
    """A hall of fame holding `genomes` (best first) in exactly that order."""
    hof = tb.hall_of_fame()
    for g, f in zip(genomes[::-1], fitness[::-1]):   # later inserts go first among ties
        hof.insert(make_individual(g, f))
    return hof


def hof_to_arrays(hof: Any, size: int) -> tuple[np.ndarray, np.ndarray]:
    if len(hof) == 0:
        return np.zeros((0, size)), np.zeros(0)
    return (np.array([np.asarray(ind) for ind in hof], dtype=np.float64),
            np.array([ind.fitness.values[0] for ind in hof], dtype=np.float64))

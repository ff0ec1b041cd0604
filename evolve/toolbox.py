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
- the hall of fame (`HallOfFame`) is DEAP's `tools.HallOfFame(k, similar=numpy.array_equal)`
  re-implemented on plain arrays (the same comparisons, bisection and tie order, tested against
  DEAP's): DEAP's costs a Fitness object and a deep copy per candidate;
- statistics (`statistics`) are DEAP's `tools.Statistics` with numpy's min, mean, std and max
  over the fitness vector, computed by the same numpy functions on the same array (hence the
  same floats) without DEAP's tuple of N values; the logbook is a list of plain dicts, the
  records DEAP's `tools.Logbook.record` would hold.

The generation loop (`evolve.ga.Evolver.advance`) runs the same operators over all its
populations at once, each population drawing from its own generator in the same order:
`select_tournaments`, `mutation_draws` / `mutate_populations`, `statistics_rows` and
`hof_update_many` give the bits of `select_tournament`, `mutate_uniform`, `statistics` and
`hof_update` applied to one population after the other (tested to the bit), in a few numpy
calls per generation instead of a few per population.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from nbcore.errors import require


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
    depend on which individuals were mutated: N doubles for the individuals, N P for the
    genes, N P for the deltas, in that order. They are drawn in one call (the same doubles as
    `random(N)`, `random((N, P))`, `uniform(-1, 1, (N, P))` one after the other: numpy's
    uniform is `low + (high - low) * next_double`)."""
    n, p = genomes.shape
    u = rng.random(n + 2 * n * p)
    ind = u[:n] < p_individual
    mask = ind[:, None] & (u[n:n + n * p].reshape(n, p) < p_gene)
    out = u[n + n * p:].reshape(n, p)                # the deltas, in place: -1 + 2 u, times m
    out *= 2.0
    out += -1.0
    out *= half_width
    out += genomes
    # min(max(.)) is np.clip's definition, without its per-call overhead
    np.maximum(out, low, out=out)
    np.minimum(out, high, out=out)
    np.copyto(out, genomes, where=~mask)
    return out, ind & mask.any(axis=1)


def select_tournaments(fitness: np.ndarray, rngs: list[np.random.Generator], k: int,
                       tournsize: int) -> np.ndarray:
    """`select_tournament(fitness[i], rngs[i], k, tournsize)` for every row i of
    `fitness[m, n]`, as indices into the flattened populations (row i's winner j is
    `i * n + j`): each generator draws its own aspirants, then one gather and one argmin
    pick the winners of all m * k tournaments (the same winners, the same generator states)."""
    m, n = fitness.shape
    aspirants = np.stack([rng.integers(0, n, size=(k, tournsize)) for rng in rngs])
    if m > 1:
        aspirants += (np.arange(m) * n)[:, None, None]
    aspirants = aspirants.reshape(m * k, tournsize)
    best = np.argmin(fitness.reshape(-1)[aspirants], axis=1)
    return aspirants[np.arange(m * k), best]


class Drawn(NamedTuple):
    """The individuals a mutation drew (`pop[r]`, `row[r]`) and their genomes before and
    after (r, P); `genes` (r, P) marks the genes drawn."""

    pop: np.ndarray
    row: np.ndarray
    genes: np.ndarray
    before: np.ndarray
    after: np.ndarray


def mutation_draws(genomes: np.ndarray, rngs: list[np.random.Generator], low: np.ndarray,
                   high: np.ndarray, half_width: np.ndarray, p_individual: float,
                   p_gene: float, buffer: np.ndarray | None = None) -> Drawn:
    """What `mutate_uniform(genomes[i], rngs[i], ...)` does to every population i of
    `genomes[m, n, P]`, for the individuals it draws for mutation (the others it copies).

    Each generator fills its own row of one buffer (`buffer`, (m, N + 2 N P) float64, or a
    new one) with its N + 2 N P doubles, the numbers `rng.random(N + 2 N P)` gives, in that
    order; then the comparisons, the arithmetic and the clamp run once for all m
    populations and only on the drawn individuals: the same operations on the same doubles
    as `mutate_uniform`, hence the same bits, in far fewer numpy calls and elements."""
    m, n, p = genomes.shape
    u = np.empty((m, n + 2 * n * p)) if buffer is None else buffer
    for i, rng in enumerate(rngs):
        rng.random(out=u[i])
    pop, row = np.nonzero(u[:, :n] < p_individual)
    genes = u[:, n:n + n * p].reshape(m, n, p)[pop, row] < p_gene
    d = u[:, n + n * p:].reshape(m, n, p)[pop, row]   # their deltas: -1 + 2 u, times m
    d *= 2.0
    d += -1.0
    d *= half_width
    before = genomes[pop, row]
    d += before
    np.maximum(d, low, out=d)
    np.minimum(d, high, out=d)
    return Drawn(pop, row, genes, before, np.where(genes, d, before))


def mutate_populations(genomes: np.ndarray, rngs: list[np.random.Generator], low: np.ndarray,
                       high: np.ndarray, half_width: np.ndarray, p_individual: float,
                       p_gene: float) -> tuple[np.ndarray, np.ndarray]:
    """`mutate_uniform(genomes[i], rngs[i], ...)` for every population i of `genomes[m, n, P]`:
    the mutated copies (m, n, P) and the masks of the mutated individuals (m, n), from
    `mutation_draws`."""
    d = mutation_draws(genomes, rngs, low, high, half_width, p_individual, p_gene)
    out = genomes.copy()
    out[d.pop, d.row] = d.after
    mutated = np.zeros(genomes.shape[:2], dtype=bool)
    mutated[d.pop, d.row] = d.genes.any(axis=1)
    return out, mutated


def build_toolbox(config: Any, layout: Any) -> Any:
    """The toolbox of a run: `init`, `select`, `mutate`, `hall_of_fame`, `statistics`
    (evaluation is the engine's, see `evolve.ga`; the logbook is a list of dicts)."""
    require("deap", "evolve")
    from deap import base

    low, high, half = layout.low, layout.high, layout.mutation
    tb = base.Toolbox()
    tb.register("init", lambda rng, n: rng.uniform(low, high, size=(n, layout.size)))
    tb.register("select", select_tournament, k=config.population, tournsize=config.tournament)
    tb.register("mutate", mutate_uniform, low=low, high=high, half_width=half,
                p_individual=config.p_individual, p_gene=config.p_gene)
    # the same operators over several populations at once (each with its own generator)
    tb.register("select_many", select_tournaments, k=config.population,
                tournsize=config.tournament)
    tb.register("mutate_many", mutate_populations, low=low, high=high, half_width=half,
                p_individual=config.p_individual, p_gene=config.p_gene)
    tb.register("mutation_draws", mutation_draws, low=low, high=high, half_width=half,
                p_individual=config.p_individual, p_gene=config.p_gene)
    tb.register("hall_of_fame", HallOfFame, config.hof_size)
    tb.register("statistics", statistics)
    tb.register("statistics_many", statistics_rows)
    return tb


def statistics(fitness: np.ndarray) -> dict[str, float]:
    """DEAP's `Statistics` record of `np.min`, `np.mean`, `np.std`, `np.max` over
    `fitness[N]`, by the ufunc reductions numpy's own functions run (`numpy.core._methods`:
    the mean is sum / N; the std is sqrt(sum((f - mean)^2) / N)), without their wrappers."""
    f = np.ascontiguousarray(fitness, dtype=np.float64).reshape(-1)
    n = f.shape[0]
    mean = np.add.reduce(f) / n
    x = f - mean
    np.multiply(x, x, out=x)
    return {"min": float(np.minimum.reduce(f)), "mean": float(mean),
            "std": float(np.sqrt(np.add.reduce(x) / n)), "max": float(np.maximum.reduce(f))}


def statistics_rows(fitness: np.ndarray) -> list[dict[str, float]]:
    """`statistics(fitness[i])` for every row i of `fitness[m, n]`: the same reductions, each
    along its contiguous row (numpy sums a row pairwise as it sums a vector), in one call
    each for all rows."""
    f = np.ascontiguousarray(fitness, dtype=np.float64)
    n = f.shape[1]
    mean = np.add.reduce(f, axis=1) / n
    x = f - mean[:, None]
    np.multiply(x, x, out=x)
    std = np.sqrt(np.add.reduce(x, axis=1) / n)
    return [{"min": a, "mean": b, "std": c, "max": d} for a, b, c, d in
            zip(np.minimum.reduce(f, axis=1).tolist(), mean.tolist(), std.tolist(),
                np.maximum.reduce(f, axis=1).tolist())]


class HallOfFame:
    """DEAP's `tools.HallOfFame(maxsize, similar=numpy.array_equal)` with lower fitness
    better (weights (-1,)), on arrays: `genomes[i]`, `fitness[i]`, best first.

    DEAP keeps `keys` (the weighted values -f, ascending) and `items` (best first); an
    individual enters if the hall is not full or `not (-f <= -worst)` (DEAP's
    `Fitness.__gt__`), and no member is `array_equal` to it; it goes in at
    `bisect_right(keys, -f)`, i.e. after the members strictly better and before those of
    equal fitness. The first candidate of an update enters an empty hall unconditionally."""

    def __init__(self, maxsize: int) -> None:
        self.maxsize = int(maxsize)
        self.keys: list[float] = []              # -fitness, ascending (DEAP's keys)
        self.genomes: list[np.ndarray] = []      # best first (DEAP's items)
        self.fitness: list[float] = []
        self._stack: np.ndarray | None = None    # the genomes as rows, for `holds`
        self._keys: list[bytes] = []             # the genomes' `_key`s, in their order
        self._count: dict[bytes, int] = {}       # how many members have each key (NaN)

    def holds(self, genome: np.ndarray) -> bool:
        """Whether a member is `numpy.array_equal` to `genome` (one comparison of all)."""
        if not self.genomes:
            return False
        if self._stack is None:
            self._stack = np.array(self.genomes, dtype=np.float64)
        return bool((self._stack == genome).all(axis=1).any())

    def __len__(self) -> int:
        return len(self.genomes)

    def insert(self, genome: np.ndarray, fitness: float) -> None:
        g = np.array(genome, dtype=np.float64)
        self._insert(g, fitness, _key(g))

    def _insert(self, genome: np.ndarray, fitness: float, key: bytes) -> None:
        """`insert` of a genome array the hall may keep as it is, and its `_key`."""
        from bisect import bisect_right

        w = -float(fitness)
        i = bisect_right(self.keys, w)
        at = len(self.genomes) - i
        self.genomes.insert(at, genome)
        self.fitness.insert(at, float(fitness))
        self.keys.insert(i, w)
        self._keys.insert(at, key)
        self._count[key] = self._count.get(key, 0) + 1
        self._stack = None

    def _drop_worst(self) -> None:
        del self.keys[0]
        del self.fitness[-1]
        del self.genomes[-1]
        key = self._keys.pop()
        if self._count[key] > 1:
            self._count[key] -= 1
        else:
            del self._count[key]
        self._stack = None

    def update(self, genomes: np.ndarray, fitness: np.ndarray) -> None:
        """DEAP's `update(population)` over the rows of `genomes` in order.

        A candidate without NaN is `array_equal` to a member exactly when their `_key`s are
        equal (one look-up); one with NaN is compared by `holds`."""
        rows = np.array(genomes, dtype=np.float64)          # members are rows of this copy
        keys = _keys(rows)
        plain = (rows == rows).all(axis=1).tolist()
        for g, key, f, simple in zip(rows, keys, fitness.tolist(), plain):
            if not self.genomes and self.maxsize != 0:
                self._insert(g, f, key)
                continue
            if len(self.genomes) < self.maxsize or not (-f <= self.keys[0]):
                if key in self._count if simple else self.holds(g):
                    continue
                if len(self.genomes) >= self.maxsize:
                    self._drop_worst()
                self._insert(g, f, key)


def _keys(rows: np.ndarray) -> list[bytes]:
    """The bytes of each row of `rows[r, P]` with -0.0 made 0.0 (adding 0.0 changes no other
    value): rows without NaN are `array_equal` exactly when their keys are equal (zero is
    the only value with two encodings; NaN equals nothing)."""
    norm = rows + 0.0
    return [norm[i].tobytes() for i in range(norm.shape[0])]


def _key(genome: np.ndarray) -> bytes:
    return (genome + 0.0).tobytes()


def hof_update(hof: HallOfFame, genomes: np.ndarray, fitness: np.ndarray) -> None:
    """`hof.update(population)` over the individuals that can enter, in population order
    (once full, only a candidate better than today's worst can: the worst only improves)."""
    if len(hof) >= hof.maxsize and len(hof):
        idx = np.flatnonzero(~(-fitness <= hof.keys[0]))
    else:
        idx = np.arange(fitness.shape[0])
    if idx.size:
        hof.update(genomes[idx], fitness[idx])


def hof_update_many(hofs: list[HallOfFame], genomes: np.ndarray, fitness: np.ndarray) -> None:
    """`hof_update(hofs[i], genomes[i], fitness[i])` for every population i of
    `genomes[m, N, P]`, `fitness[m, N]`: for full halls the test of who can enter is one
    comparison for all, and only the halls with a candidate are updated."""
    if not all(len(h) >= h.maxsize and len(h) for h in hofs):
        for h, g, f in zip(hofs, genomes, fitness):
            hof_update(h, g, f)
        return
    can = ~(-fitness <= np.array([h.keys[0] for h in hofs])[:, None])
    for i in np.flatnonzero(can.any(axis=1)).tolist():
        idx = np.flatnonzero(can[i])
        hofs[i].update(genomes[i][idx], fitness[i][idx])


def hof_from_arrays(tb: Any, genomes: np.ndarray, fitness: np.ndarray) -> HallOfFame:
    """A hall of fame holding `genomes` (best first) in exactly that order."""
    hof = tb.hall_of_fame()
    for g, f in zip(genomes[::-1], fitness[::-1]):   # later inserts go first among ties
        hof.insert(g, f)
    return hof


def hof_to_arrays(hof: HallOfFame, size: int) -> tuple[np.ndarray, np.ndarray]:
    if len(hof) == 0:
        return np.zeros((0, size)), np.zeros(0)
    return (np.array(hof.genomes, dtype=np.float64), np.array(hof.fitness, dtype=np.float64))

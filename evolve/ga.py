"""The paper's generation loop, on numpy populations, one population at a time.

    generation 0:  N random genomes (uniform in the search domains), evaluated
    generation g:  N tournaments of M -> offspring; mutate (0.4 / 0.6, uniform, clamped);
                   EVERY offspring evaluated on generation g's new training episode
                   (survivors never keep a score from an older episode); hall of fame update
    after G:       hall of fame + final population re-evaluated on `final_episodes` more
                   episodes; the population's result is the lowest mean RMSAE

Randomness, all derived from the run seed S with `numpy.random.SeedSequence(S, spawn_key=...)`:

- (1, g): generation g's training episode (set-points and the noise seed), shared by all
  populations (common random numbers: selection compares individuals on the same episode);
- (2, p): population p's generator (initial genomes, tournaments, mutations): its state is
  the only RNG state of a run, and checkpoints store it;
- (3, g): generation g's randomized plant; (4, g): generation g's radar dropouts;
- (5,): the final re-evaluation episodes; (6,): the robustness plants.

Populations are independent given S, so they can run in any order, in lockstep, on other
processes or machines (dask) and give the same numbers; the evaluator must give a genome the
same fitness whatever the batch and thread count (the Rust and numpy engines do).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple

import numpy as np

from evolve.config import EvolveConfig

EPISODE, POPULATION, PLANT, DROPOUT, FINAL, ROBUST = 1, 2, 3, 4, 5, 6


def derived_seed(seed: int, *key: int) -> int:
    """A 63-bit integer seed for the stream `key` of a run with seed `seed`."""
    ss = np.random.SeedSequence(seed, spawn_key=tuple(int(k) for k in key))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def population_rng(seed: int, p: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed,
                                                                      spawn_key=(POPULATION, p))))


def row_hash(bits: np.ndarray) -> np.ndarray:
    """A 64-bit hash of each row of `bits[N, P]` (uint64): a weighted sum, wrapping."""
    mult = (np.arange(1, bits.shape[1] + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
            | np.uint64(1))
    h = (bits * mult).sum(axis=1, dtype=np.uint64)
    return h ^ (h >> np.uint64(29))


def distinct_rows(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, inverse) of the distinct rows of `a[N, P]` (float64): `a[first]` holds each
    distinct row once, in order of first appearance, and `a[first][inverse] == a` bitwise.

    Rows are grouped by a 64-bit multiplicative hash of their bytes (a sort of N integers,
    not of N rows), then every row is checked against its group's first row bitwise; a row
    that differs (a hash collision) becomes its own distinct row, so the result is exact."""
    n = a.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    bits = np.ascontiguousarray(a).view(np.uint64)
    _, first, inverse = np.unique(row_hash(bits), return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    rep = first[inverse]                             # each row's group's first row
    odd = np.flatnonzero(np.any(bits != bits[rep], axis=1))
    if odd.size:                                     # collisions: exact, slowly
        keys = {bits[i].tobytes(): int(i) for i in first[::-1]}
        for i in odd:
            rep[i] = keys.setdefault(bits[i].tobytes(), int(i))
    order = np.unique(rep)                           # first appearances, ascending
    pos = np.empty(n, dtype=np.intp)
    pos[order] = np.arange(order.size)
    return order, pos[rep]


def distinct_labels(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`distinct_rows` for rows known by labels (`labels[N]` integers, equal where the rows
    are): (first, inverse), the first of each label in order of first appearance."""
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty(order.size, dtype=np.intp)
    rank[order] = np.arange(order.size)
    return first[order], rank[inverse.reshape(-1)]


def distinct_labelled(a: np.ndarray, labels: np.ndarray, hashes: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`distinct_rows(a)` for rows that carry labels and hashes, and the labels made equal
    for all bitwise-equal rows: (first, inverse, labels). `labels[N]` are equal only for
    bitwise-equal rows of `a[N, P]` (equal rows may have different ones), `hashes[N]` are
    the rows' `row_hash`.

    The rows are grouped by hash. A group of one label is one distinct row (equal labels
    are equal rows), the usual case, and no row is compared; in a group of several labels
    (equal rows labelled apart, or a hash collision) the rows are compared by their bytes
    and the equal ones get one label. Exact, as `distinct_rows`."""
    if labels.shape[0] == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), labels
    _, first, inverse = np.unique(hashes, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    odd = np.flatnonzero(labels != labels[first[inverse]])
    if odd.size:
        bits = np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)
        seen: dict[bytes, int] = {}
        merge: dict[int, int] = {}
        for i in np.flatnonzero(np.isin(inverse, inverse[odd])).tolist():
            label = int(labels[i])
            to = seen.setdefault(bits[i].tobytes(), label)
            if to != label:
                merge[label] = to
        labels = labels.copy()
        for label, to in merge.items():
            labels[labels == label] = to
        first, inverse = distinct_labels(labels)
        return first, inverse, labels
    order = np.argsort(first)
    rank = np.empty(order.size, dtype=np.intp)
    rank[order] = np.arange(order.size)
    return first[order], rank[inverse], labels


@dataclass
class PopState:
    """Everything about one population between two generations (plain arrays and dicts)."""

    index: int
    generation: int                 # last evaluated generation; -1 before generation 0
    genomes: np.ndarray             # (N, P)
    fitness: np.ndarray             # (N,) on generation `generation`'s episode (NaN before)
    hof_genomes: np.ndarray         # (<= k, P), best first
    hof_fitness: np.ndarray         # (<= k,)
    rng_state: dict[str, Any]       # numpy bit generator state (JSON-able)
    logbook: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class _Live:
    """One population while it advances: its last snapshot and the live objects built from it
    (generator, hall of fame and logbook records, current genomes and their fitness)."""

    state: PopState
    rng: np.random.Generator
    hof: Any
    log: list[dict[str, Any]]
    genomes: np.ndarray
    fitness: np.ndarray
    labels: np.ndarray | None = None    # equal only for bitwise-equal genomes (`advance`)
    hashes: np.ndarray | None = None    # their `row_hash`

    @classmethod
    def resume(cls, st: PopState, tb: Any) -> _Live:
        from evolve.toolbox import hof_from_arrays

        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = st.rng_state
        return cls(st, rng, hof_from_arrays(tb, st.hof_genomes, st.hof_fitness),
                   list(st.logbook),
                   st.genomes, st.fitness)

    def snapshot(self, gen: int, size: int) -> PopState:
        from evolve.toolbox import hof_to_arrays

        hg, hf = hof_to_arrays(self.hof, size)
        return PopState(self.state.index, max(gen, self.state.generation), self.genomes,
                        self.fitness, hg, hf, self.rng.bit_generator.state,
                        list(self.log))     # records are never changed once written


class Bred(NamedTuple):
    """Populations of one shape stacked: genomes (m, N, P), labels and hashes (m, N) (see
    `Evolver.advance`), fitness (m, N) (None before they are scored)."""

    genomes: np.ndarray
    labels: np.ndarray
    hashes: np.ndarray
    fitness: np.ndarray | None


class _Labels:
    """Labels of the genomes of an `advance` (equal only for bitwise-equal genomes) and
    their hashes: exact ones at the start, `fresh` ones for new genomes."""

    def __init__(self, work: list[_Live]) -> None:
        self.next = 0
        if not work:
            return
        stacked = np.ascontiguousarray(np.concatenate([w.genomes for w in work]),
                                       dtype=np.float64)
        _, inverse = distinct_rows(stacked)
        hashes = row_hash(stacked.view(np.uint64))
        i = 0
        for w in work:
            n = w.genomes.shape[0]
            w.labels, w.hashes = inverse[i:i + n], hashes[i:i + n]
            i += n
        self.next = int(inverse.max(initial=-1)) + 1

    def fresh(self, k: int) -> np.ndarray:
        """k labels no genome has had."""
        out = np.arange(self.next, self.next + k, dtype=np.intp)
        self.next += k
        return out


def _same_shape(active: list[_Live]) -> list[list[_Live]]:
    """`active` in batches of populations of one shape (one batch in a run), in order."""
    batches: dict[tuple[int, ...], list[_Live]] = {}
    for w in active:
        batches.setdefault(w.genomes.shape, []).append(w)
    return list(batches.values())


@dataclass
class FinalResult:
    """A population's re-evaluation: candidates are its hall of fame then its population."""

    index: int
    genomes: np.ndarray             # (k + N, P)
    train_fitness: np.ndarray       # (k + N,) fitness when last scored during evolution
    final_fitness: np.ndarray       # (k + N,) mean RMSAE over the final episodes
    n_hof: int
    labels: list[str] | None = None  # where each candidate came from (None: hof/population)
    notes: list[dict[str, Any] | None] | None = None  # per candidate (e.g. a template's gains)

    def source(self, i: int) -> str:
        if self.labels is not None:
            return self.labels[i]
        return "hall_of_fame" if i < self.n_hof else "population"

    @property
    def best(self) -> int:
        return int(np.argmin(self.final_fitness))


class Evolver:
    """The per-process machinery of a run: layout, toolbox, engine, plant."""

    def __init__(self, config: EvolveConfig, engine: str | None = None) -> None:
        from evolve.engines import get_engine, resolve_name
        from evolve.plants import resolve_plant
        from evolve.toolbox import build_toolbox
        from snnir.genome import layout

        self.config = config
        self.kind = config.controller
        self._check_engine(engine or config.engine)
        self.engine = get_engine(resolve_name(engine or config.engine, config.needs))
        self.plant = resolve_plant(config.plant)
        hidden = None if self.kind == "pid" else config.hidden
        self.layout = layout(self.kind, hidden=hidden, edges=config.edges, dt=self.plant.dt)
        self.toolbox = build_toolbox(config, self.layout)
        self.flight = None
        if config.world == "flight":
            from snnir.flight import FlightModel

            self.flight = FlightModel(randomize_pct=float(config.randomize_plant))

    def _check_engine(self, name: str) -> None:
        from evolve.engines import ENGINES, resolve_name
        from nbcore.errors import UserError

        spec = ENGINES.get(resolve_name(name, self.config.needs))
        missing = sorted(self.config.needs - (spec.features if spec else frozenset()))
        if missing:
            flags = {"delay": "--sensor-delay", "dropout": "--dropout",
                     "flight": "--world flight", "effort": "--effort"}
            raise UserError(f"engine {resolve_name(name, self.config.needs)} does not support "
                            f"{', '.join(flags[m] for m in missing)}; use --engine numpy")

    # ------------------------------------------------------------------ episodes

    def episode(self, gen: int) -> tuple[np.ndarray, int]:
        """Generation `gen`'s training references (1, T) and noise seed."""

        s = derived_seed(self.config.seed, EPISODE, gen)
        return self._references(s, self.config.train_episodes), derived_seed(s, 0)

    def _references(self, s: int, n: int) -> np.ndarray:
        from snnir.episode import training_references

        low, high = self.config.setpoint_range
        return training_references(s, n_setpoints=self.config.n_setpoints,
                                   hold_s=self.config.hold_s, dt=self.plant.dt, low=low,
                                   high=high, n_episodes=n)

    def world(self, refs: np.ndarray, seed: int, plant: Any = None, *, noise: bool = True,
              training: bool = True) -> Any:
        """The scenario of `refs` in the run's training world: SPEC's episode (radar noise,
        and in training the delay and dropouts), or the flight model's; with the effort term."""
        from snnir.episode import Scenario

        if self.flight is not None:
            model = self.flight if training else self.flight.replace(randomize_pct=0.0)
            return Scenario.of_flight(model, refs, seed, effort=self.config.effort)
        return Scenario(plant or self.plant, refs, self.config.noise if noise else 0.0, seed,
                        effort=self.config.effort)

    def scenario(self, gen: int) -> Any:
        """Generation `gen`'s `snnir.episode.Scenario`: its training episode on its plant,
        with the radar delay and dropouts of the config."""
        from snnir.episode import Scenario

        refs, noise_seed = self.episode(gen)
        if self.flight is not None:
            return self.world(refs, noise_seed)
        return Scenario(self.plant_at(gen), refs, self.config.noise, noise_seed,
                        delay=self.config.sensor_delay, dropout=self.dropout_at(gen, refs.shape),
                        effort=self.config.effort)

    def plant_at(self, gen: int) -> Any:
        if not self.config.randomize_plant:
            return self.plant
        from evolve.plants import randomized

        return randomized(self.plant, self.config.randomize_plant,
                          derived_seed(self.config.seed, PLANT, gen))[0]

    def dropout_at(self, gen: int, shape: tuple[int, int]) -> np.ndarray | None:
        if not self.config.dropout:
            return None
        rng = np.random.Generator(np.random.PCG64(derived_seed(self.config.seed, DROPOUT, gen)))
        return rng.random(shape) < self.config.dropout

    def evaluate(self, genomes: np.ndarray, gen: int) -> np.ndarray:
        """Fitness of every genome on generation `gen`'s episode (+inf where it diverged)."""
        return self.engine(self.layout, genomes, self.scenario(gen))

    def evaluate_many(self, populations: list[np.ndarray], gen: int) -> list[np.ndarray]:
        """Every individual of every population scored on generation `gen`'s episode, in one
        evaluator call over the distinct genomes (an unmutated copy gets its twin's score on
        this episode: the evaluator is deterministic, so this is its re-evaluation)."""
        if not populations:
            return []
        stacked = np.ascontiguousarray(np.concatenate(populations), dtype=np.float64)
        first, inverse = distinct_rows(stacked)
        f = self.evaluate(stacked[first], gen)[inverse]
        out, i = [], 0
        for pop in populations:
            out.append(f[i:i + pop.shape[0]])
            i += pop.shape[0]
        return out

    # ------------------------------------------------------------------ populations

    def init_state(self, p: int) -> PopState:
        from evolve.starts import start_genome
        from evolve.toolbox import mutate_uniform

        rng = population_rng(self.config.seed, p)
        start = start_genome(self.config, self.layout)
        if start is None:
            genomes = self.toolbox.init(rng, self.config.population)
        else:               # the start and N - 1 mutants of it (every gene may mutate)
            tiled = np.tile(start, (self.config.population, 1))
            genomes, _ = mutate_uniform(tiled, rng, self.layout.low, self.layout.high,
                                        self.layout.mutation, 1.0, self.config.p_gene)
            genomes[0] = start
        return PopState(p, -1, genomes, np.full(self.config.population, np.nan),
                        np.zeros((0, self.layout.size)), np.zeros(0),
                        rng.bit_generator.state)

    def advance(self, states: list[PopState], until: int,
                on_generation: Callable[[int, list[dict[str, Any]]], None] | None = None
                ) -> list[PopState]:
        """Run `states` in lockstep up to generation `until` (inclusive); new states.

        `on_generation(gen, records)` gets the logbook records of each generation.

        The populations of one shape breed together: each draws from its own generator
        (tournaments, then mutation) and the numpy work of selection, mutation, hall of
        fame and statistics runs once for all of them (`toolbox.select_tournaments`,
        `mutation_draws`, `hof_update_many`, `statistics_rows`: one population's operators,
        the same bits). The evaluator scores each distinct genome once, as `evaluate_many`
        does, without hashing and comparing every genome every generation: each genome
        carries a label (equal only for bitwise-equal genomes) and its `row_hash`; an
        offspring that is its parent's copy keeps both, any other gets a new label and its
        hash, and `distinct_labelled` merges the labels of equal genomes."""
        from evolve.toolbox import hof_update_many

        tb = self.toolbox
        work = [_Live.resume(st, tb) for st in states]
        labels = _Labels(work)
        # each batch's populations stacked as the last generation left them (its offspring
        # arrays, whose rows the populations' genomes are), and its mutation's buffer
        stacked: dict[tuple[int, ...], Bred] = {}
        buffers: dict[tuple[int, ...], np.ndarray] = {}
        gen = min(st.generation for st in states) + 1
        while gen <= until:
            active = [w for w in work if w.state.generation < gen]
            batches = _same_shape(active)
            bred = []
            for batch in batches:
                key = tuple(id(w) for w in batch)
                if key not in stacked:
                    stacked[key] = Bred(*(np.stack([getattr(w, f) for w in batch]) for f in
                                          ("genomes", "labels", "hashes", "fitness")))
                bred.append(self._breed(batch, gen, labels, stacked[key], buffers))
            where = {id(w): pos for pos, w in enumerate(active)}
            bred = self._score(bred, [[where[id(w)] for w in b] for b in batches], gen)
            stacked = {}
            recs: dict[int, dict[str, Any]] = {}
            with np.errstate(invalid="ignore", over="ignore"):    # +inf (diverged) scores
                for batch, b in zip(batches, bred):
                    hof_update_many([w.hof for w in batch], b.genomes, b.fitness)
                    stats = tb.statistics_many(b.fitness)
                    diverged = np.count_nonzero(np.isinf(b.fitness), axis=1).tolist()
                    for i, w in enumerate(batch):
                        rec = {"gen": gen, "pop": w.state.index,
                               "nevals": int(b.fitness.shape[1]), **stats[i],
                               "hof": w.hof.fitness[0], "diverged": diverged[i]}
                        w.log.append(rec)
                        w.genomes, w.labels, w.hashes, w.fitness = (
                            b.genomes[i], b.labels[i], b.hashes[i], b.fitness[i])
                        recs[id(w)] = rec
                    stacked[tuple(id(w) for w in batch)] = b
            records = [recs[id(w)] for w in active]
            if on_generation is not None:
                on_generation(gen, records)
            gen += 1
        return [w.snapshot(until, self.layout.size) for w in work]

    def _breed(self, batch: list[_Live], gen: int, labels: _Labels, pops: Bred,
               buffers: dict[tuple[int, ...], np.ndarray]) -> Bred:
        """Generation `gen`'s offspring (m, N, P) of populations of one shape, stacked in
        `pops`, with their labels and hashes (no fitness yet); generation 0's are the
        populations as they are."""
        if gen <= 0:
            return pops._replace(fitness=None)
        tb = self.toolbox
        m, n, p = pops.genomes.shape
        rngs = [w.rng for w in batch]
        win = tb.select_many(pops.fitness, rngs)
        out = pops.genomes.reshape(m * n, p)[win].reshape(m, -1, p)   # parents, then mutated
        k = out.shape[1]
        buf = buffers.get(out.shape)
        if buf is None:
            buf = buffers[out.shape] = np.empty((m, k + 2 * k * p))
        d = tb.mutation_draws(out, rngs, buffer=buf)
        out[d.pop, d.row] = d.after
        lab, hsh = pops.labels.reshape(-1)[win], pops.hashes.reshape(-1)[win]
        # a drawn individual keeps its parent's label if no bit changed (a mutation may give
        # back its parent, clamped at a bound; and 0.0 is not -0.0)
        changed = (d.after.view(np.uint64) != d.before.view(np.uint64)).any(axis=1)
        new = (d.pop * k + d.row)[changed]
        lab[new] = labels.fresh(new.size)
        hsh[new] = row_hash(d.after[changed].view(np.uint64))
        return Bred(out, lab.reshape(m, k), hsh.reshape(m, k), None)

    def _score(self, bred: list[Bred], at: list[list[int]], gen: int) -> list[Bred]:
        """Every batch's offspring with its fitness (m, N) on generation `gen`'s episode
        (and the labels of equal genomes merged): one evaluator call over the distinct
        genomes (`distinct_labelled`), each scored once, in the populations' order
        (`at[j][i]`: where population i of batch j is among them)."""
        if not bred:
            return []
        if len(bred) == 1:
            b = bred[0]
            m, n, p = b.genomes.shape
            first, inverse, labels = distinct_labelled(b.genomes.reshape(m * n, p),
                                                       b.labels.reshape(-1),
                                                       b.hashes.reshape(-1))
            f = self.evaluate(b.genomes.reshape(m * n, p)[first], gen)[inverse]
            return [b._replace(labels=labels.reshape(m, n), fitness=f.reshape(m, n))]
        pops = sorted((pos, j, i) for j, where in enumerate(at) for i, pos in enumerate(where))
        stacked, labels, hashes = (np.concatenate([getattr(bred[j], f)[i] for _, j, i in pops])
                                   for f in ("genomes", "labels", "hashes"))
        first, inverse, labels = distinct_labelled(stacked, labels, hashes)
        f = self.evaluate(stacked[first], gen)[inverse]
        parts: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        start = 0
        for _, j, i in pops:
            n = bred[j].labels.shape[1]
            parts[j, i] = (labels[start:start + n], f[start:start + n])
            start += n
        return [b._replace(labels=np.stack([parts[j, i][0] for i in range(len(at[j]))]),
                           fitness=np.stack([parts[j, i][1] for i in range(len(at[j]))]))
                for j, b in enumerate(bred)]

    # ------------------------------------------------------------------ final

    def final_references(self) -> tuple[np.ndarray, int]:
        s = derived_seed(self.config.seed, FINAL)
        return self._references(s, self.config.final_episodes), derived_seed(s, 0)

    def final_scores(self, genomes: np.ndarray) -> np.ndarray:
        """Fitness on the held-out final episodes (nominal plant, radar noise, no delay or
        dropouts; the flight world without plant randomization)."""
        refs, noise_seed = self.final_references()
        return self.engine(self.layout, genomes, self.world(refs, noise_seed, training=False))

    def finalize(self, st: PopState) -> FinalResult:
        """Re-evaluate the hall of fame and the final population on the final episodes."""
        genomes = np.concatenate([st.hof_genomes, st.genomes])
        train = np.concatenate([st.hof_fitness, st.fitness])
        return FinalResult(st.index, genomes, train, self.final_scores(genomes),
                           st.hof_genomes.shape[0])


# ---------------------------------------------------------------- process-level entry points
# (top-level functions so that dask can ship them to workers; each worker builds its own
#  Evolver once per config and engine)

_CACHE: dict[Any, Evolver] = {}


def clear_cache() -> None:
    """Forget the evolvers built in this process (after an engine is re-registered)."""
    _CACHE.clear()


def evolver_for(config: EvolveConfig, engine: str) -> Evolver:
    from evolve.engines import revision

    key = (repr(config.settings(engine=engine)), engine, revision())
    ev = _CACHE.get(key)
    if ev is None:
        if len(_CACHE) > 8:
            _CACHE.clear()
        ev = _CACHE[key] = Evolver(config, engine)
    return ev


def advance_task(config: EvolveConfig, engine: str, states: list[PopState],
                 until: int) -> list[PopState]:
    return evolver_for(config, engine).advance(states, until)


def finalize_task(config: EvolveConfig, engine: str, state: PopState) -> FinalResult:
    return evolver_for(config, engine).finalize(state)

"""Runs of the protocol: `run(config, out_dir)` and `sweep(config, seeds, out_dir)`.

A run advances all its populations segment by segment (a segment ends at the next multiple
of `checkpoint_every`, or at the last generation), checkpoints after each segment, then
re-evaluates every population's hall of fame and final population and writes the run folder
(FORMATS.md, "Evolution run folder"). Locally the populations advance in lockstep in this
process; with dask each (run, population) segment is a task on a worker.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from evolve import checkpoint
from evolve.config import EvolveConfig, diff_settings, upgrade_settings
from evolve.ga import (
    ROBUST,
    FinalResult,
    PopState,
    advance_task,
    derived_seed,
    evolver_for,
    finalize_task,
)
from nbcore.errors import UserError

LOG_COLUMNS = ("gen", "pop", "nevals", "min", "mean", "std", "max", "hof", "diverged")
#: What a run (or sweep) writes into its folder (FORMATS.md): a folder holding any of these
#: holds a run; `evolve --force` removes these and nothing else.
RUN_ENTRIES = ("best.json", "hall_of_fame", "logbook.csv", "final.csv", "fitness.png",
               "robustness.json", "run.json", "checkpoint", "sweep.json", "seed-*")


@dataclass
class Result:
    """What a run gives: the best network and how it was found."""

    best_net: Any                    # snnir.Network, fitness in meta
    fitness: float                   # mean RMSAE over the final episodes [m]
    genome: np.ndarray
    population: int                  # which population it came from
    source: str                      # "hall_of_fame" or "population"
    logbook: list[dict[str, Any]]    # all populations' records (LOG_COLUMNS)
    finals: list[FinalResult]
    settings: dict[str, Any]
    engine: str
    waypoint_rmsae: float            # RMSAE on the paper's evaluation waypoints (nominal plant)
    robustness: dict[str, Any] | None = None
    out_dir: Path | None = None
    resumed_from: int | None = None
    wall_s: float = 0.0
    hall_of_fame: list[tuple[Any, float]] = field(default_factory=list)


@dataclass
class _Job:
    config: EvolveConfig
    engine: str
    settings: dict[str, Any]
    out_dir: Path | None
    states: list[PopState]
    resumed_from: int | None = None
    search: Any = None               # cmaes: the evolve.cmaes.Restarts
    iteration: int = 0               # cmaes: iterations done
    search_log: list[dict[str, Any]] = field(default_factory=list)   # cmaes: logbook
    # the logbooks' text of its last checkpoint, for the next one (checkpoint.save)
    logbook_text: checkpoint.LogbookText = field(default_factory=checkpoint.LogbookText)

    @property
    def generation(self) -> int:
        if self.config.optimizer == "cmaes":
            return self.iteration - 1
        return min(s.generation for s in self.states)

    def logbook(self) -> list[dict[str, Any]]:
        if self.config.optimizer == "cmaes":
            return list(self.search_log)
        return sorted((rec for st in self.states for rec in st.logbook),
                      key=lambda r: (r["gen"], r["pop"]))


# ------------------------------------------------------------------------------- public


def run(config: EvolveConfig, out_dir: str | Path | None = None, *, resume: bool = False,
        dask: Any = None, progress: str = "auto", progress_every: int = 10) -> Result:
    """One run of the protocol. `out_dir`: the run folder (None: nothing written, no
    checkpoints); `resume`: continue its checkpoint; `dask`: None, "local", a scheduler
    address or a `distributed.Client`; `progress`: auto | bar | plain | none (plain: a line
    every `progress_every` generations)."""
    return sweep(config, [config.seed], out_dir, resume=resume, dask=dask, progress=progress,
                 progress_every=progress_every, _single=True)[0]


def sweep(config: EvolveConfig, seeds: list[int], out_dir: str | Path | None = None, *,
          resume: bool = False, dask: Any = None, progress: str = "auto",
          progress_every: int = 10, _single: bool = False) -> list[Result]:
    """The same protocol for several seeds (one run folder `out_dir/seed-S` each); with dask
    every population of every seed is a task."""
    from evolve.distributed import make_executor

    t0 = time.perf_counter()
    jobs = []
    for s in seeds:
        cfg = config.replace(seed=int(s))
        d = None if out_dir is None else (Path(out_dir) if _single else
                                          Path(out_dir) / f"seed-{int(s)}")
        # in a sweep, a seed that had not started when the sweep stopped starts afresh
        fresh = not _single and d is not None and not checkpoint.exists(d) and (
            not d.exists() or not any(d.iterdir()))
        jobs.append(_prepare(cfg, d, resume and not fresh))
    executor = make_executor(dask)
    try:
        for job in jobs:
            if job.config.optimizer == "cmaes":
                _evolve_search(job, progress)
            else:
                _evolve(job, executor, progress, progress_every)
        finals = _finalize(jobs, executor)
    finally:
        if executor is not dask:
            executor.close()
    results = []
    for job, fin in zip(jobs, finals):
        res = _result(job, fin, executor)
        res.wall_s = time.perf_counter() - t0
        if job.out_dir is not None:
            _write_run(job, res)
        results.append(res)
    if out_dir is not None and not _single:
        _write_sweep(Path(out_dir), config, results)
    _refuse_diverged(results)
    return results


def _refuse_diverged(results: list[Result]) -> None:
    """A run whose best scored +inf (every candidate's final episodes diverged, SPEC section
    5) has no controller to give: say so, exit non-zero (its diagnostics are kept)."""
    from nbcore.errors import Diverged

    bad = [r for r in results if not np.isfinite(r.fitness)]
    if not bad:
        return
    seeds = ", ".join(str(r.settings["seed"]) for r in bad)
    where = bad[0].out_dir
    held = (f"; {where} holds logbook.csv, final.csv and run.json (no best.json)"
            if where is not None else "")
    raise Diverged(f"no controller found (seed {seeds}): every candidate's final episodes "
                   f"diverged, best fitness +inf (SPEC section 5); the plant or the search "
                   f"domains cannot give a stable loop{held}")


# ------------------------------------------------------------------------------- stages


def _prepare(config: EvolveConfig, out_dir: Path | None, resume: bool) -> _Job:
    from evolve.engines import resolve_name

    if out_dir is not None and out_dir.exists() and not out_dir.is_dir():
        raise UserError("exists and is not a folder", where=str(out_dir))
    if resume:
        if out_dir is None:
            raise UserError("--resume needs the run folder (-o RUN_DIR)")
        if config.optimizer == "cmaes":
            generation, saved, search, log = checkpoint.load_search(out_dir)
            states: list[PopState] = []
        else:
            generation, saved, states = checkpoint.load(out_dir)
        saved = upgrade_settings(saved)
        engine = (saved.get("engine") if config.engine == "auto"
                  else resolve_name(config.engine, config.needs))
        settings = config.settings(engine=engine)
        diff = diff_settings(saved, settings)
        if diff:
            shown = ", ".join(f"{k} ({saved.get(k)!r} in the checkpoint, now {settings.get(k)!r})"
                              for k in diff[:3])
            raise UserError(f"--resume with settings that differ from the checkpoint's: {shown}"
                            + (f" and {len(diff) - 3} more" if len(diff) > 3 else ""),
                            where=str(out_dir))
        if config.optimizer == "cmaes":
            return _Job(config, str(engine), settings, out_dir, [], resumed_from=generation,
                        search=search, iteration=generation, search_log=log)
        if len(states) != config.populations or any(s.generation != generation for s in states):
            raise UserError("corrupt checkpoint: population records do not match its settings",
                            where=str(checkpoint.path_of(out_dir)))
        return _Job(config, str(engine), settings, out_dir, states, resumed_from=generation)
    if out_dir is not None and out_dir.exists() and any(
            any(out_dir.glob(name)) for name in RUN_ENTRIES):
        raise UserError("the run folder exists; pass --resume to continue it, or choose a new "
                        "folder", where=str(out_dir))
    engine = resolve_name(config.engine, config.needs)
    ev = evolver_for(config, engine)
    settings = config.settings(engine=engine, plant=ev.plant)
    if config.optimizer == "cmaes":
        from evolve import cmaes_job

        return _Job(config, engine, settings, out_dir, [], search=cmaes_job.start(config, ev))
    states = [ev.init_state(p) for p in range(config.populations)]
    return _Job(config, engine, settings, out_dir, states)


def _targets(job: _Job) -> list[int]:
    g, last, k = job.generation, job.config.generations, job.config.checkpoint_every
    if job.out_dir is None or k <= 0:
        return [last] if g < last else []
    out = []
    while g < last:
        g = min(last, (g // k + 1) * k if g >= 0 else min(k, last))
        out.append(g)
    return out


def _evolve(job: _Job, executor: Any, progress: str, every: int = 10) -> None:
    bar = _Progress(job, progress, every)
    try:
        for target in _targets(job):
            if executor.name == "local":
                ev = evolver_for(job.config, job.engine)
                job.states = ev.advance(job.states, target, on_generation=bar.update)
            else:
                n = len(job.states)
                res = executor.map(advance_task, [job.config] * n, [job.engine] * n,
                                   [[s] for s in job.states], [target] * n)
                job.states = [r[0] for r in res]
                bar.update(target, [s.logbook[-1] for s in job.states])
            if job.out_dir is not None and job.config.checkpoint_every > 0:
                checkpoint.save(job.out_dir, target, job.settings, job.states,
                                job.logbook_text)
                bar.checkpoint(target)
    finally:
        bar.close()


def _evolve_search(job: _Job, progress: str) -> None:
    """A CMA-ES run (`evolve.cmaes_job`), checkpointed every `checkpoint_every` iterations."""
    from evolve import cmaes_job

    ev = evolver_for(job.config, job.engine)
    bar = _Progress(job, progress)
    k = job.config.checkpoint_every if job.out_dir is not None else 0
    try:
        while job.search.stopped is None:
            until = (job.iteration // k + 1) * k if k > 0 else 10**18
            job.iteration = cmaes_job.advance(job.search, ev, job.iteration, until,
                                              job.search_log, bar.update)
            if k > 0:
                checkpoint.save_search(job.out_dir, job.iteration, job.settings, job.search,
                                       job.search_log)
                bar.checkpoint(job.iteration)
    finally:
        bar.close()


def _finalize(jobs: list[_Job], executor: Any) -> list[list[FinalResult]]:
    from evolve import cmaes_job

    searches = {id(j): [cmaes_job.finalize(j.search, j.config, evolver_for(j.config, j.engine))]
                for j in jobs if j.config.optimizer == "cmaes"}
    if len(searches) == len(jobs):
        return [searches[id(j)] for j in jobs]
    tasks = [(job, st) for job in jobs for st in job.states]
    res = executor.map(finalize_task, [j.config for j, _ in tasks], [j.engine for j, _ in tasks],
                       [s for _, s in tasks])
    out, i = [], 0
    for job in jobs:
        out.append(searches.get(id(job)) or res[i:i + len(job.states)])
        i += len(job.states)
    return out


def _scoring(engine: str) -> str:
    """The engine that scores a result: the search's, in float64 (rust for rust-f32)."""
    return "rust" if engine == "rust-f32" else engine


def _result(job: _Job, finals: list[FinalResult], executor: Any) -> Result:

    cfg = job.config
    best_pop = min(finals, key=lambda f: (f.final_fitness[f.best], f.index))
    i = best_pop.best
    genome = best_pop.genomes[i]
    fitness = float(best_pop.final_fitness[i])
    source = best_pop.source(i)
    ev = evolver_for(cfg, job.engine)
    # the result is scored in f64 also when the search ran in f32
    wp_ev = evolver_for(cfg, _scoring(job.engine))
    wp_rmsae = float(wp_ev.engine(wp_ev.layout, genome[None, :], _waypoints(cfg, wp_ev))[0])
    meta = {"name": f"evolved-{cfg.controller}", "fitness": fitness,
            "fitness_kind": f"mean RMSAE [m] over {cfg.final_episodes} final episodes",
            "train_fitness": _finite(best_pop.train_fitness[i]), "population": best_pop.index,
            "source": source, "seed": cfg.seed, "generations": cfg.generations,
            "waypoint_rmsae": wp_rmsae}
    if cfg.preset != "paper" or cfg.optimizer != "ga":
        meta.update(preset=cfg.preset, optimizer=cfg.optimizer, world=cfg.world)
    note = best_pop.notes[i] if best_pop.notes else None
    if note:
        meta["template"] = note          # the gains the network was built with
    net = ev.layout.network(genome, meta=meta)
    hof = []
    for f in finals:
        for r in range(f.n_hof):
            m = {"name": f"hof-pop{f.index}-{r}", "fitness": float(f.final_fitness[r]),
                 "train_fitness": float(f.train_fitness[r]), "population": f.index, "rank": r}
            hof.append((ev.layout.network(f.genomes[r], meta=m), float(f.final_fitness[r])))
    logbook = job.logbook()
    res = Result(net, fitness, genome.copy(), best_pop.index, source, logbook, finals,
                 job.settings, job.engine, wp_rmsae, out_dir=job.out_dir,
                 resumed_from=job.resumed_from, hall_of_fame=hof)
    if cfg.robustness:
        res.robustness = robustness(cfg, genome, _scoring(job.engine), cfg.robustness)
    return res


def robustness(config: EvolveConfig, genome: np.ndarray, engine: str | None = None,
               n: int = 20, pct: float | None = None) -> dict[str, Any]:
    """RMSAE of one genome on the evaluation waypoints for `n` randomized plants (+-pct %,
    default the run's --randomize-plant or 10 %), and on the nominal plant."""
    from evolve.plants import randomized

    ev = evolver_for(config, engine or config.engine)
    pct = float(pct if pct is not None else (config.randomize_plant or 10.0))
    wp = _waypoints(config, ev)
    g = np.asarray(genome, dtype=np.float64)[None, :]
    nominal = float(ev.engine(ev.layout, g, wp)[0])
    if ev.flight is not None:     # the flight model draws a plant per episode from its seed
        from snnir.episode import Scenario

        model = ev.flight.replace(randomize_pct=pct)
        vals = [float(ev.engine(ev.layout, g, Scenario.of_flight(
            model, wp.references, derived_seed(config.seed, ROBUST, 1, i)))[0])
            for i in range(n)]
        arr = np.array(vals)
        return {"plants": n, "pct": pct, "nominal_rmsae": nominal, "rmsae": vals,
                "mean": float(arr.mean()), "sd": float(arr.std(ddof=1)) if n > 1 else 0.0,
                "max": float(arr.max()), "min": float(arr.min()), "world": "flight"}
    plants = randomized(ev.plant, pct, derived_seed(config.seed, ROBUST, 1), n)
    vals = [float(ev.engine(ev.layout, g, wp.with_plant(p))[0]) for p in plants]
    arr = np.array(vals)
    return {"plants": n, "pct": pct, "nominal_rmsae": nominal, "rmsae": vals,
            "mean": float(arr.mean()), "sd": float(arr.std(ddof=1)) if n > 1 else 0.0,
            "max": float(arr.max()), "min": float(arr.min()),
            "plant_coefficients": [{"d1": p.d1, "d2": p.d2, "n1": p.n1, "n2": p.n2}
                                   for p in plants]}


def _waypoints(config: EvolveConfig, ev: Any) -> Any:
    """The paper's evaluation waypoints (60 s holds) in the run's world: SPEC's episode from
    0 m with the radar noise, or the flight model's (`fly --sim`'s) from 1.0 m."""
    from snnir.episode import Scenario, waypoint_references

    seed = derived_seed(config.seed, ROBUST, 0)
    if ev.flight is not None:
        from snnir.flight import flight_references
        from snnir.paper import PAPER_HOLD_S, PAPER_WAYPOINTS

        return Scenario.of_flight(ev.flight.replace(randomize_pct=0.0),
                                  flight_references(PAPER_WAYPOINTS, PAPER_HOLD_S), seed)
    return Scenario(ev.plant, waypoint_references(dt=ev.plant.dt), config.noise, seed)


# ------------------------------------------------------------------------------- outputs


def _versions(engine: str) -> dict[str, Any]:
    import importlib.metadata as md

    out: dict[str, Any] = {"engine": engine}
    for pkg in ("numpy", "deap", "distributed", "matplotlib"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    if engine in ("rust", "rust-f32"):
        from backends.cpu import KERNEL_VERSION

        out["backends.cpu"] = KERNEL_VERSION
    return out


def _write_run(job: _Job, res: Result) -> None:
    import snnir
    from nbcore.fileio import finite, write_csv, write_json
    from nbcore.provenance import provenance

    d = job.out_dir
    if d is None:
        return
    cfg = job.config
    found = bool(np.isfinite(res.fitness))     # else: no controller (see _refuse_diverged)
    if found:
        snnir.save(res.best_net, d / "best.json", provenance=provenance(seed=cfg.seed))
    for net, fit in res.hall_of_fame:
        if not np.isfinite(fit):
            continue
        snnir.save(net, d / "hall_of_fame" / f"{net.meta['name'].removeprefix('hof-')}.json",
                   provenance=provenance(seed=cfg.seed))
    # records of checkpoints written before 0.2 have no "diverged" count
    write_csv(d / "logbook.csv", LOG_COLUMNS,
              ([r.get(c, 0) for c in LOG_COLUMNS] for r in res.logbook), seed=cfg.seed)
    rows = []
    for f in res.finals:
        for i in range(f.genomes.shape[0]):
            rows.append((f.index, i, f.source(i),
                         float(f.train_fitness[i]), float(f.final_fitness[i])))
    write_csv(d / "final.csv", ("pop", "candidate", "source", "train_fitness", "final_fitness"),
              rows, seed=cfg.seed)
    if found:
        _plot(d / "fitness.png", res, cfg)
    if res.robustness is not None:
        write_json(d / "robustness.json", finite({"provenance": provenance(seed=cfg.seed),
                                                  **res.robustness}))
    write_json(d / "run.json", finite({
        "format": "neuroblimp-evolve-run", "version": 1,
        "provenance": provenance(seed=cfg.seed),
        "settings": job.settings,
        "layout": evolver_for(cfg, job.engine).layout.to_dict(),
        "execution": {"checkpoint_every": cfg.checkpoint_every, "robustness": cfg.robustness,
                      "resumed_from": job.resumed_from, "wall_s": res.wall_s,
                      "extra": cfg.extra},
        "versions": _versions(job.engine),
        "result": {"fitness": res.fitness, "population": res.population, "source": res.source,
                   "waypoint_rmsae": res.waypoint_rmsae,
                   "divergent_evaluations": sum(int(r.get("diverged", 0))
                                                for r in res.logbook)
                   + sum(int(np.isinf(f.final_fitness).sum()) for f in res.finals),
                   "final_best_per_population": [float(f.final_fitness[f.best])
                                                 for f in res.finals],
                   "diverged": not found},
    }))


def _plot(path: Path, res: Result, cfg: EvolveConfig) -> None:
    from nbcore.errors import require

    require("matplotlib", "sim")
    # a Figure without pyplot (no figure manager, nothing to close): the same Agg drawing
    from matplotlib.figure import Figure

    from nbcore.fileio import savefig

    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    gen = np.array([r["gen"] for r in res.logbook])
    pop = np.array([r["pop"] for r in res.logbook])
    lo = np.array([r["min"] for r in res.logbook], dtype=np.float64)
    mean = np.array([r["mean"] for r in res.logbook], dtype=np.float64)
    for p in range(cfg.populations):
        at = pop == p
        line, = ax.plot(gen[at], lo[at], lw=1, label=f"pop {p} best")
        ax.plot(gen[at], mean[at], lw=0.6, ls=":", color=line.get_color())
    ax.set_yscale("log")
    ax.set_xlabel("generation")
    ax.set_ylabel("RMSAE on the generation's episode [m]")
    # a fixed title height and legend corner: matplotlib's automatic ones measure every tick
    # label and test every line point (most of the figure's time, none of its content)
    ax.set_title(f"{cfg.controller.upper()}: {cfg.populations} x {cfg.population}, seed "
                 f"{cfg.seed}; final best {res.fitness:.3f} m (dotted: mean)", fontsize=9,
                 y=1.0)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    fig.subplots_adjust(left=0.1, right=0.97, top=0.91, bottom=0.12)
    _ticks_in_view(ax)
    # zlib level 1: the same pixels, a few per cent more bytes, a third of the encoding time
    savefig(fig, path, dpi=110, pil_kwargs={"compress_level": 1})


def _ticks_in_view(ax: Any) -> None:
    """Fix each axis' ticks to the locations its own locators give inside the view (the
    same ticks drawn, the same pixels): matplotlib builds a tick object, five artists, for
    every location a locator returns, also those outside the view that it does not draw (a
    log axis' minor locator returns whole decades of them), which was most of the figure's
    time. Call it once the limits and the axes' size are final."""
    from matplotlib.ticker import FixedLocator

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(FixedLocator(_drawn(axis, axis.get_majorticklocs())))
        axis.set_minor_locator(FixedLocator(_drawn(axis, axis.get_minorticklocs())))


def _drawn(axis: Any, locs: Any) -> list[float]:
    """The locations of `locs` that matplotlib draws on `axis`: inside the view interval,
    in the axis' scale, within 1e-10 of its length (`Axis._update_ticks`' test)."""
    to_scale = axis.get_transform().transform
    a, b = sorted(to_scale(np.sort(np.asarray(axis.get_view_interval(), dtype=np.float64))))
    tol = (b - a) * 1e-10
    locs = np.asarray(locs, dtype=np.float64)
    at = to_scale(locs)
    return [float(v) for v in locs[(a - tol <= at) & (at <= b + tol)]]


def _write_sweep(out_dir: Path, config: EvolveConfig, results: list[Result]) -> None:
    from nbcore.fileio import finite, write_json
    from nbcore.provenance import provenance

    fit = np.array([r.fitness for r in results])
    wp = np.array([r.waypoint_rmsae for r in results])
    write_json(out_dir / "sweep.json", finite({
        "provenance": provenance(),
        "seeds": [r.settings["seed"] for r in results],
        "fitness": fit.tolist(), "waypoint_rmsae": wp.tolist(),
        "fitness_mean": float(fit.mean()), "fitness_sd": float(fit.std(ddof=1)) if
        len(fit) > 1 else 0.0,
        "waypoint_mean": float(wp.mean()), "waypoint_sd": float(wp.std(ddof=1)) if
        len(wp) > 1 else 0.0,
    }))


# ------------------------------------------------------------------------------- progress


class _Progress:
    """tqdm on a terminal; otherwise (and with `plain`) one line every `every` generations,
    plus the first and the last: the same lines, at the same generations, for every run of
    the same settings (dask runs report at the ends of their segments)."""

    def __init__(self, job: _Job, mode: str, every: int = 10) -> None:
        if every < 1:
            raise UserError(f"--progress-every must be >= 1, got {every}")
        self.last_gen = job.config.generations
        self.every = int(every)
        self.mode = mode
        if mode == "auto":
            self.mode = "bar" if sys.stderr.isatty() else "plain"
        self.bar = None
        self.seed = job.config.seed
        done = job.generation + 1
        if self.mode == "bar":
            from nbcore.errors import require

            tqdm = require("tqdm", "sim").tqdm
            self.bar = tqdm(total=self.last_gen + 1, initial=done,
                            desc=f"evolve seed {self.seed}", unit="gen", leave=False)
        elif self.mode == "plain":
            k = job.config.final_episodes
            print(f"evolve seed {self.seed}: a line every {self.every} generations. 'episode': "
                  "RMSAE on the generation's training episode (a new one each generation); "
                  "'hall of fame': the best RMSAE any individual scored on its own training "
                  f"episode (optimistic); the final fitness re-scores the hall of fame and the "
                  f"final population on {k} new episodes", file=sys.stderr, flush=True)
        self.done = done

    def update(self, gen: int, records: list[dict[str, Any]]) -> None:
        if not records:
            return
        best = min(r["min"] for r in records)
        mean = float(np.mean([r["mean"] for r in records]))
        hof = min(r["hof"] for r in records)
        if self.bar is not None:
            self.bar.update(gen + 1 - self.done)
            self.bar.set_postfix(episode_best=f"{best:.3f}", mean=f"{mean:.3f}",
                                 hof_train=f"{hof:.3f}", refresh=False)
        elif self.mode == "plain" and (gen % self.every == 0 or gen == self.last_gen):
            print(f"gen {gen}/{self.last_gen}: episode best {best:.4f} m, mean {mean:.4f} m; "
                  f"hall of fame (training) {hof:.4f} m", file=sys.stderr, flush=True)
        self.done = gen + 1

    def checkpoint(self, gen: int) -> None:
        if self.mode == "plain":
            print(f"checkpoint gen {gen}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _finite(x: Any) -> float | None:
    """A float for JSON, None where it is not finite (a CMA-ES mean or start has no training
    score of its own)."""
    v = float(x)
    return v if np.isfinite(v) else None

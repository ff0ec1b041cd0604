"""Evolution benchmark: the paper's full protocol, the authors' per-individual loop, DEAP's
bookkeeping, and the quality of the evolved controllers.

    .venv/bin/python bench/evolve.py [--engine auto] [--quality-seeds 5] [--json OUT.json]

1. Wall time of the full protocol (5 populations x 100 x 300 generations, SNN, run folder
   with checkpoints every 25 generations) and seconds per generation.
2. Side by side, in the same process: `bench/torch_baseline.py`'s per-individual PyTorch loop
   (the authors' approach) timed on a few individuals and extrapolated to the same protocol.
3. Bookkeeping: DEAP's classic loop on 100 list genomes (selTournament, clone, per-gene
   mutation, HallOfFame) vs this package's vectorized loop with an evaluator that costs
   nothing.
4. Quality: RMSAE of the evolved SNN, ANN and PID on the paper's evaluation waypoints
   (3, 2, 1, 2.5, 1.5 m, 60 s each, radar noise 0.1 m), nominal plant, over seeds 0..S-1.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from typing import Any

# this file is named evolve.py: keep its folder from shadowing the evolve package
if sys.path and os.path.abspath(sys.path[0]) == os.path.dirname(os.path.abspath(__file__)):
    sys.path.pop(0)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from evolve import EvolveConfig, run, sweep  # noqa: E402
from evolve.engines import register_engine, resolve_name  # noqa: E402


def _steps(cfg: EvolveConfig) -> int:
    """Network steps of a whole protocol (training and final re-evaluation)."""
    t = int(round(cfg.n_setpoints * cfg.hold_s / 0.2))
    train = cfg.populations * (cfg.generations + 1) * cfg.population * t
    final = cfg.populations * (cfg.population + cfg.hof_size) * cfg.final_episodes * t
    return train + final


def protocol(engine: str) -> dict[str, Any]:
    from evolve.engines import get_engine

    cfg = EvolveConfig(controller="snn", engine=engine, seed=0)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = run(cfg, os.path.join(d, "run"), progress="none")
        wall = time.perf_counter() - t0
    # the same run again through a counting wrapper: how many genomes the evaluator simulated
    inner = get_engine(engine).evaluate
    rows = [0]

    def counting(kind: str, genomes: np.ndarray, *a: Any, **kw: Any) -> np.ndarray:
        rows[0] += len(genomes)
        return inner(kind, genomes, *a, **kw)

    register_engine("bench-count", counting)
    again = run(cfg.replace(engine="bench-count"), progress="none")
    steps = _steps(cfg)
    train_rows = cfg.populations * (cfg.generations + 1) * cfg.population
    return {"engine": res.engine, "wall_s": wall, "s_per_generation": wall / cfg.generations,
            "s_per_population_generation": wall / (cfg.generations * cfg.populations),
            "network_steps": steps, "ns_per_step": 1e9 * wall / steps,
            "evaluated_fraction": rows[0] / (train_rows + cfg.populations * (cfg.population +
                                                                         cfg.hof_size)),
            "same_result_through_wrapper": again.fitness == res.fitness,
            "fitness": res.fitness, "waypoint_rmsae": res.waypoint_rmsae}


def baseline(individuals: int) -> dict[str, Any] | None:
    here = os.path.dirname(os.path.abspath(__file__))
    sys.path.insert(0, here)
    try:
        import torch_baseline
    except ImportError:
        return None
    finally:
        sys.path.remove(here)
    try:
        r = torch_baseline.steps_per_second(individuals=individuals, steps=750)
    except ImportError:          # torch not installed
        return None
    cfg = EvolveConfig()
    steps = _steps(cfg)
    us = r["us_per_step"]
    return {"individuals": individuals, "us_per_step": us,
            "s_per_population_generation": us * 1e-6 * cfg.population * 750,
            "protocol_s_1core": us * 1e-6 * steps,
            "protocol_s_2cores": us * 1e-6 * steps / 2}


def deap_bookkeeping(generations: int = 300, n: int = 100, p: int = 80) -> float:
    """Seconds per generation of DEAP's classic loop on list genomes (no evaluation)."""
    import random

    from deap import base, creator, tools

    from snnir.genome import layout

    if not hasattr(creator, "BenchFitness"):
        creator.create("BenchFitness", base.Fitness, weights=(-1.0,))
        creator.create("BenchList", list, fitness=creator.BenchFitness)
    lay = layout("snn")
    low, high, m = lay.low.tolist(), lay.high.tolist(), lay.mutation.tolist()

    def mutate(ind: list[float]) -> tuple[list[float]]:
        for i in range(len(ind)):
            if random.random() < 0.6:
                ind[i] = min(high[i], max(low[i], ind[i] + random.uniform(-m[i], m[i])))
        return (ind,)

    tb = base.Toolbox()
    tb.register("select", tools.selTournament, tournsize=4)
    tb.register("mutate", mutate)
    random.seed(0)
    pop = [creator.BenchList(random.uniform(a, b) for a, b in zip(low, high)) for _ in range(n)]
    fits = np.random.default_rng(0).random((generations, n))
    for ind, f in zip(pop, fits[0]):
        ind.fitness.values = (f,)
    hof = tools.HallOfFame(5)
    t0 = time.perf_counter()
    for g in range(generations):
        off = [tb.clone(ind) for ind in tb.select(pop, n)]
        for ind in off:
            if random.random() < 0.4:
                tb.mutate(ind)
            del ind.fitness.values
        for ind, f in zip(off, fits[g]):      # every individual re-scored (new episode)
            ind.fitness.values = (float(f),)
        hof.update(off)
        pop = off
    return (time.perf_counter() - t0) / generations


def ours_bookkeeping() -> dict[str, float]:
    """The full protocol (5 x 100 x 300) with an evaluator that returns noise at no cost."""
    def free(kind: str, genomes: np.ndarray, plant: Any, refs: Any, noise: float, seed: int,
             **_: Any) -> np.ndarray:
        return np.random.default_rng(seed).random(len(genomes)) + genomes[:, 0] * 1e-3

    register_engine("bench-free", free)
    cfg = EvolveConfig(controller="snn", engine="bench-free")
    t0 = time.perf_counter()
    run(cfg, progress="none")
    wall = time.perf_counter() - t0
    return {"protocol_s": wall, "ms_per_population_generation":
            1e3 * wall / (cfg.populations * (cfg.generations + 1))}


def quality(engine: str, seeds: int) -> dict[str, Any]:
    out = {}
    for kind in ("snn", "ann", "pid"):
        t0 = time.perf_counter()
        res = sweep(EvolveConfig(controller=kind, engine=engine), list(range(seeds)),
                    progress="none")
        wp = np.array([r.waypoint_rmsae for r in res])
        fit = np.array([r.fitness for r in res])
        out[kind] = {"waypoint_mean": float(wp.mean()),
                     "waypoint_sd": float(wp.std(ddof=1)) if seeds > 1 else 0.0,
                     "final_mean": float(fit.mean()),
                     "final_sd": float(fit.std(ddof=1)) if seeds > 1 else 0.0,
                     "waypoint": wp.tolist(), "wall_s": time.perf_counter() - t0}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--engine", default="auto")
    ap.add_argument("--baseline-individuals", type=int, default=3)
    ap.add_argument("--quality-seeds", type=int, default=5, help="0 to skip")
    ap.add_argument("--json", metavar="OUT.json")
    args = ap.parse_args()
    engine = resolve_name(args.engine)
    rep: dict[str, Any] = {"cpus": os.cpu_count(), "engine": engine}
    rep["protocol"] = pr = protocol(engine)
    print(f"full protocol (SNN, 5 x 100 x 300, {engine}): {pr['wall_s']:.2f} s, "
          f"{pr['s_per_generation'] * 1e3:.1f} ms per generation of 5 x 100, "
          f"{pr['ns_per_step']:.0f} ns per network step of the protocol "
          f"({pr['evaluated_fraction']:.0%} of the genomes distinct and simulated)", flush=True)
    rep["torch_baseline"] = bl = baseline(args.baseline_individuals)
    if bl is None:
        print("torch baseline: bench/torch_baseline.py or torch missing")
    else:
        print(f"torch per-individual loop ({bl['individuals']} individuals, measured): "
              f"{bl['us_per_step']:.1f} us per step -> {bl['s_per_population_generation']:.1f} s "
              f"per generation of 100; full protocol {bl['protocol_s_1core']:.0f} s on 1 core, "
              f"{bl['protocol_s_2cores']:.0f} s on 2 (extrapolated); speed-up "
              f"{bl['protocol_s_1core'] / pr['wall_s']:.0f}x (1 core) / "
              f"{bl['protocol_s_2cores'] / pr['wall_s']:.0f}x (2 cores)", flush=True)
    dk = deap_bookkeeping()
    ob = ours_bookkeeping()
    rep["bookkeeping"] = {"deap_list_ms_per_generation": dk * 1e3,
                          "deap_list_protocol_s": dk * 5 * 301, **ob}
    print(f"bookkeeping: DEAP list loop {dk * 1e3:.2f} ms per generation of 100 "
          f"({dk * 5 * 301:.1f} s per protocol); ours {ob['ms_per_population_generation']:.3f} "
          f"ms ({ob['protocol_s']:.2f} s per protocol, all but the evaluator)", flush=True)
    if args.quality_seeds:
        rep["quality"] = q = quality(engine, args.quality_seeds)
        for kind, v in q.items():
            print(f"quality {kind}: waypoint RMSAE {v['waypoint_mean']:.3f} +- "
                  f"{v['waypoint_sd']:.3f} m, final-episode RMSAE {v['final_mean']:.3f} +- "
                  f"{v['final_sd']:.3f} m over {args.quality_seeds} seeds "
                  f"({v['wall_s']:.0f} s)", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rep, fh, indent=2)


if __name__ == "__main__":
    main()

"""Lava simulation benchmarks (figures in BENCHMARKS.md, "Lava simulation"), side by side:

1. graph build time (passes + Lava process construction) and compile time (Lava's compiler and
   runtime start, with the first step) of the paper's 10-5-1 SNN, float and fixed;
2. Lava simulation steps per second (one network, RingBuffer input, CPU, lava-nc 0.10) against
   the CPU kernel (`backends.cpu`, f64 and fixed `Kernel.run`) and the numpy references, in the
   same run;
3. the closed loop in Lava (plant as a Lava process) on SPEC's waypoint schedule: RMSAE under
   Lava against the CPU closed loop and the CPU loop delayed by the Lava pipeline's latency, for
   the best of a seeded random search (the CPU evaluator on the training schedule).

    .venv/bin/python bench/lava.py [--json OUT.json] [--steps 1000] [--search 4000]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
# `python bench/lava.py` puts bench/ first on sys.path, where this file would shadow lava-nc.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))


def _net(seed: int):
    import snnir
    from snnir.genome import layout, random_genomes

    g = random_genomes(layout("snn"), 1, np.random.default_rng(seed))[0]
    return snnir.from_genome("snn", g)


def lava_throughput(steps: int) -> dict:
    from backends.loihi_stub import lower
    from backends.loihi_stub.graph import build

    net = _net(1)
    rng = np.random.default_rng(2)
    errors = rng.normal(0.0, 0.5, size=(1, steps + 1))
    out = {}
    for mode in ("float", "fixed"):
        t0 = time.perf_counter()
        plan = lower(net, mode)
        t_lower = time.perf_counter() - t0
        g = build(plan, steps + 1, source="ring", errors=errors)
        try:
            g.run(1)
            t1 = time.perf_counter()
            g.run(steps)
            t_run = time.perf_counter() - t1
        finally:
            g.stop()
        out[mode] = {"processes": len(g.procs), "lower_s": t_lower,
                     "build_s": t_lower + g.build_s, "compile_s": g.compile_s,
                     "steps": steps, "run_s": t_run, "steps_per_s": steps / t_run,
                     "ms_per_step": 1e3 * t_run / steps}
    return out


def cpu_throughput(steps: int) -> dict:
    from snnir.fixed import compile as fixed_compile
    from snnir.reference import compile as ref_compile

    net = _net(1)
    errors = np.random.default_rng(2).normal(0.0, 0.5, size=steps)
    out = {}
    try:
        import backends.cpu as cpu

        if cpu.AVAILABLE:
            big = np.random.default_rng(3).normal(0.0, 0.5, size=200_000)
            for mode in ("f64", "fixed"):
                k = cpu.compile(net, mode)
                t = time.perf_counter()
                k.run(big)
                dt = time.perf_counter() - t
                out[f"cpu_{mode}"] = {"steps": big.size, "steps_per_s": big.size / dt}
    except ImportError:
        pass
    for name, ctrl in (("reference", ref_compile(net)), ("reference_fixed", fixed_compile(net))):
        t = time.perf_counter()
        ctrl.run(errors)
        dt = time.perf_counter() - t
        out[name] = {"steps": steps, "steps_per_s": steps / dt}
    return out


def closed_loop(n_search: int) -> dict:
    import backends.cpu as cpu
    import snnir
    from backends.loihi_stub.closed_loop import compare_closed_loop
    from blimp.model import default_plant
    from snnir.episode import Scenario, training_references, waypoint_references
    from snnir.genome import layout, random_genomes

    plant = default_plant().linear()
    train = training_references(0, n_episodes=3)
    g = random_genomes(layout("snn"), n_search, np.random.default_rng(4))
    fit = cpu.evaluate_population(layout("snn"), g, Scenario(plant, train, 0.1, 0))
    best = snnir.from_genome("snn", g[int(np.argmin(fit))])
    refs = waypoint_references()[0]
    out = {"search": {"genomes": n_search, "best_training_rmsae": float(np.min(fit)),
                      "median_training_rmsae": float(np.median(fit))}}
    for mode in ("float", "fixed"):
        out[mode] = compare_closed_loop(best, plant, refs, mode=mode, noise_std=0.1, seed=1)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--search", type=int, default=4000)
    ap.add_argument("--json", help="write the figures to this JSON file")
    args = ap.parse_args()
    res = {"machine": {"cpus": os.cpu_count()},
           "lava": lava_throughput(args.steps),
           "cpu": cpu_throughput(args.steps),
           "closed_loop": closed_loop(args.search)}
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        from nbcore.fileio import write_json
        from nbcore.provenance import provenance

        write_json(args.json, {**res, "provenance": provenance()})
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""CPU kernel benchmarks (figures in BENCHMARKS.md, "CPU kernel"), measured side by side:

1. closed-loop evaluation throughput, network steps per second, of the paper's SNN
   (500 random domain genomes x one 750-step episode, plant and noise included): the Rust
   evaluator (`backends.cpu.evaluate_population`) beside the evaluator before issue 19
   (`_native.evaluate_population_baseline`, bit for bit the same values) in the same run, on
   both cores and one thread; the ANN and PID per step and the SNN in float32 lanes; the numpy
   reference (`snnir.episode`), and the authors' per-individual PyTorch loop
   (`bench/torch_baseline.py`, when torch is installed); the paper's protocol (5 x 100 x 300)
   on both evaluators;
2. one `Kernel.step` call from Python; 3. the native step inside `Kernel.run`;
4. instructions per step from `valgrind --tool=callgrind` (repeatable), when valgrind exists
   (`--profile`: per function, the evaluator beside its baseline);
5. the flight model's episode (SPEC section 5b) beside SPEC's episode in the same run.

    .venv/bin/python bench/kernel.py [--json OUT.json] [--repeats 20] [--flight-only]
                                     [--evaluator-only] [--no-protocol] [--protocol-only]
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
sys.path.insert(0, str(ROOT))


def best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def evaluator(repeats: int, n_genomes: int = 500) -> dict:
    import backends.cpu as cpu
    from backends.cpu import _native
    from snnir import episode
    from snnir.genome import layout, random_genomes

    plant = episode.LinearPlant(-1.942617, 0.943260, -0.014989, 0.020243, 0.2)
    refs = episode.training_references(0)
    scenario = episode.Scenario(plant, refs, 0.1, 0)
    out: dict = {"genomes": n_genomes, "steps": refs.shape[1], "noise_std": 0.1}
    for kind in ("snn", "ann", "pid"):
        lay = layout(kind)
        g = random_genomes(lay, n_genomes, np.random.default_rng(0))
        n = g.shape[0] * refs.shape[1]
        args = (lay.native(), g, plant.coefficients, refs, 0.1, 0)
        runs = {"rust": lambda par, a=args: _native.evaluate_population(*a, par),
                "baseline": lambda par, a=args: _native.evaluate_population_baseline(*a, par)}
        if kind == "snn":
            runs["rust_f32"] = lambda par, a=args: _native.evaluate_population(*a, par, "f32")
        res: dict = {}
        for label, par in (("all_cores", True), ("one_thread", False)):
            # interleaved, best of `repeats` each: the machine's load hits both alike
            best = {name: float("inf") for name in runs}
            for _ in range(repeats):
                for name, fn in runs.items():
                    t = time.perf_counter()
                    fn(par)
                    best[name] = min(best[name], time.perf_counter() - t)
            for name, dt in best.items():
                res[f"{name}_{label}"] = {"seconds": dt, "steps_per_s": n / dt}
            res[f"speedup_{label}"] = best["baseline"] / best["rust"]
        res["bit_identical_to_baseline"] = bool(np.array_equal(runs["rust"](True),
                                                               runs["baseline"](True)))
        out[kind] = res
    lay = layout("snn")
    g = random_genomes(lay, 100, np.random.default_rng(0))
    n = g.shape[0] * refs.shape[1]
    dt = best_of(lambda: episode.evaluate_population(lay, g, scenario), 3)
    out["numpy_reference_100"] = {"seconds": dt, "steps_per_s": n / dt}
    dt = best_of(lambda: cpu.evaluate_population(lay, g, scenario), repeats)
    out["rust_100"] = {"seconds": dt, "steps_per_s": n / dt}
    try:
        sys.path.insert(0, str(ROOT / "bench"))
        try:
            import torch_baseline
        finally:   # bench/evolve.py would shadow the evolve package
            sys.path.remove(str(ROOT / "bench"))

        t = torch_baseline.steps_per_second(individuals=3, steps=750)
        out["torch_per_individual"] = {"steps_per_s": t["steps_per_s"],
                                       "us_per_step": t["us_per_step"]}
    except ImportError as exc:
        out["torch_per_individual"] = {"skipped": f"torch not installed ({exc.name})"}
    out["speedup_vs_numpy"] = out["rust_100"]["steps_per_s"] / \
        out["numpy_reference_100"]["steps_per_s"]
    return out


def protocol(repeats: int = 2) -> dict:
    """The paper's protocol (`EvolveConfig()`: 5 populations x 100 x 300 generations, SNN,
    run folder written) on the Rust evaluator and on the baseline, alternately, best of
    `repeats`: the same result (the evaluators agree bit for bit)."""
    import tempfile

    import backends.cpu as cpu
    from backends.cpu import _native
    from evolve import EvolveConfig, run
    from evolve.engines import ENGINES, register_engine

    def baseline(layout, genomes, scenario):   # the plain episode only (the paper's)
        g = np.ascontiguousarray(np.atleast_2d(genomes), dtype=np.float64)
        return _native.evaluate_population_baseline(
            layout.native(), g, scenario.plant.coefficients,
            np.ascontiguousarray(scenario.references), float(scenario.noise_std),
            int(scenario.seed) % 2**64).mean(axis=1)

    inside = [0.0]

    def timed(layout, genomes, scenario):   # the Rust engine, its time summed up
        t = time.perf_counter()
        out = cpu.evaluate_population(layout, genomes, scenario)
        inside[0] += time.perf_counter() - t
        return out

    register_engine("bench-baseline", baseline)
    register_engine("bench-rust-timed", timed, tuple(ENGINES["rust"].features))
    best = {"rust": float("inf"), "bench-baseline": float("inf"),
            "bench-rust-timed": float("inf")}
    split = (float("inf"), 0.0)            # (evaluator, the rest) of the fastest timed run
    fitness = {}
    for _ in range(repeats):
        for engine in best:
            inside[0] = 0.0
            with tempfile.TemporaryDirectory() as d:
                t = time.perf_counter()
                res = run(EvolveConfig(controller="snn", engine=engine, seed=0),
                          os.path.join(d, "run"), progress="none")
                dt = time.perf_counter() - t
            best[engine] = min(best[engine], dt)
            if engine == "bench-rust-timed" and dt <= best[engine]:
                split = (inside[0], dt - inside[0])
            fitness[engine] = res.fitness
    return {"rust_s": best["rust"], "baseline_s": best["bench-baseline"],
            "speedup": best["bench-baseline"] / best["rust"],
            # where the time of a run goes: inside the Rust evaluator, and the Python around it
            # (selection, mutation, statistics, hall of fame, checkpoints, run folder, plot)
            "rust_timed_s": best["bench-rust-timed"], "rust_timed_evaluator_s": split[0],
            "rust_timed_python_s": split[1],
            "same_result": fitness["rust"] == fitness["bench-baseline"]
            == fitness["bench-rust-timed"]}


def flight(repeats: int, n_genomes: int = 100) -> dict:
    """The flight model's episode (SPEC section 5b, `FlightModel()`: `fly --sim`'s world)
    beside SPEC's episode, in the same process: network steps (genomes x ticks) per second of
    the paper's SNN on the training schedule (750 ticks), PID and ANN on the flight model."""
    import backends.cpu as cpu
    from snnir import episode
    from snnir.flight import FlightModel
    from snnir.genome import layout, random_genomes

    plant = episode.LinearPlant(-1.942617, 0.943260, -0.014989, 0.020243, 0.2)
    refs = episode.training_references(0)
    out: dict = {"genomes": n_genomes, "ticks": refs.shape[1]}
    scenarios = {"spec_episode": episode.Scenario(plant, refs, 0.1, 0),
                 "spec_episode_effort": episode.Scenario(plant, refs, 0.1, 0, effort=0.1),
                 "flight_model": episode.Scenario.of_flight(FlightModel(), refs, 0),
                 "flight_model_faults": episode.Scenario.of_flight(
                     FlightModel(dropout=0.1, noise_std=0.02, randomize_pct=10.0), refs, 0)}
    for kind in ("snn", "ann", "pid"):
        lay = layout(kind)
        g = random_genomes(lay, n_genomes, np.random.default_rng(0))
        if kind == "pid":
            g[:] = [1.0, 0.02, 2.0]       # random PIDs crash at once (a cheap, idle world)
        n = g.shape[0] * refs.shape[1]
        res = {}
        for name, sc in scenarios.items():
            if kind != "snn" and name != "flight_model":
                continue
            for label, par in (("all_cores", True), ("one_thread", False)):
                dt = best_of(lambda sc=sc, par=par, lay=lay, g=g: cpu.evaluate_population(
                    lay, g, sc, parallel=par), repeats)
                res[f"{name}_{label}"] = {"seconds": dt, "steps_per_s": n / dt}
        if kind == "snn":
            res["flight_over_spec"] = res["flight_model_all_cores"]["steps_per_s"] / \
                res["spec_episode_all_cores"]["steps_per_s"]
        out[kind] = res
    return out


def kernel_steps() -> dict:
    import backends.cpu as cpu
    import snnir

    net = snnir.load(ROOT / "examples" / "snn.json")
    out = {}
    for mode in ("f64", "f32", "fixed"):
        k = cpu.compile(net, mode)
        step = k.step
        n = 200_000
        es = np.random.default_rng(0).normal(0, 0.4, n).tolist()
        t = time.perf_counter()
        for e in es:
            step(e)
        py = (time.perf_counter() - t) / n
        big = np.random.default_rng(1).normal(0, 0.4, 2_000_000)
        k.reset()
        native = best_of(lambda k=k, big=big: k.run(big), 5) / big.size
        out[mode] = {"python_step_us": py * 1e6, "native_step_ns": native * 1e9}
    return out


def callgrind() -> dict:
    from neuroblimp.callgrind import kernel_instructions_per_step

    res = kernel_instructions_per_step()
    if res is None:
        return {"skipped": "valgrind or cargo not installed (apt-get install valgrind)"}
    return {"single_kernel_step": res["instructions_per_step"],
            "evaluator_network_step": res["evaluator_network_step"],
            "evaluator_network_step_baseline": res["evaluator_network_step_baseline"],
            "evaluator_flight_step": res["evaluator_flight_step"], "note": res["note"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", help="write the figures to this file")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--no-callgrind", action="store_true")
    ap.add_argument("--flight-only", action="store_true",
                    help="only the flight model beside SPEC's episode (section 5 of the output)")
    ap.add_argument("--evaluator-only", action="store_true",
                    help="only the evaluator beside its baseline, and the protocol (section 1)")
    ap.add_argument("--no-protocol", action="store_true", help="skip the paper's protocol")
    ap.add_argument("--protocol-only", action="store_true",
                    help="only the paper's protocol (5 x 100 x 300, run folder written) on the "
                    "Rust evaluator, its baseline, and the Rust one timed inside")
    ap.add_argument("--profile", action="store_true", help="only callgrind's instructions per "
                    "network step by function, the evaluator beside its baseline (AVX2 build)")
    args = ap.parse_args()
    if args.profile:
        from neuroblimp.callgrind import PROFILED, function_profile

        _emit({"callgrind_profile": function_profile(tuple(PROFILED))}, args.json)
        return
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    if args.protocol_only:
        res = {"cpus": os.cpu_count(), "load_1min": load,
               "protocol": protocol(max(1, args.repeats))}
        res["load_1min_end"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
        _emit(res, args.json)
        return
    if args.flight_only:
        res = {"cpus": os.cpu_count(), "load_1min": load, "flight": flight(args.repeats)}
        _emit(res, args.json)
        return
    res = {"cpus": os.cpu_count(), "load_1min": load, "evaluator": evaluator(args.repeats)}
    if not args.no_protocol:
        res["protocol"] = protocol()
    if args.evaluator_only:
        res["load_1min_end"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
        _emit(res, args.json)
        return
    res.update(flight=flight(args.repeats), kernel=kernel_steps())
    if not args.no_callgrind:
        res["callgrind"] = callgrind()
    _emit(res, args.json)


def _emit(res: dict, path: str | None) -> None:
    text = json.dumps(res, indent=2)
    print(text)
    if path:
        Path(path).write_text(text + "\n")


if __name__ == "__main__":
    main()

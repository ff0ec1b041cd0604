"""PyTorch backend: population throughput against the Rust evaluator, and BPTT vs evolution.

    .venv/bin/python bench/torch_backend.py [--device cpu|cuda] [--sizes 100,1000,10000]
        [--episodes 10] [--populations 5 --population 100 --generations 300] [--epochs 100]
        [--threads T] [--skip-training] [--json OUT.json]

Part 1 evaluates N random SNN genomes x R episodes of the paper's 750-step training schedule
(noise 0.1 m) with torch (float64 and float32, on --device) and, in the same run, with the
Rust `backends.cpu.evaluate_population` (all cores) or, where it is not built, the numpy
reference; it reports genome-steps per second, the ratio and the largest fitness difference.

Part 2 scores, on the same evaluation (evolution's final episodes and the paper's waypoint
schedule for the same seed), an SNN evolved with `evolve.runner` (the paper's 5 x 100 x 300
by default, fastest engine), an SNN trained from random genomes by BPTT, and the evolved SNN
fine-tuned by BPTT; wall times are measured in the same run. Timing runs are never tests.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def baseline() -> tuple[str, Any]:
    try:
        import backends.cpu as cpu

        if getattr(cpu, "AVAILABLE", False):
            return "rust", cpu.evaluate_population
    except ImportError:
        pass
    from snnir.episode import evaluate_population

    return "numpy", evaluate_population


def throughput(args: argparse.Namespace) -> list[dict[str, Any]]:
    import torch

    from backends.torch.episode import evaluate_population as tev
    from evolve.plants import resolve_plant
    from snnir.episode import training_references
    from snnir.genome import layout, random_genomes

    plant = resolve_plant(None)
    refs = training_references(1, n_episodes=args.episodes)
    name, base = baseline()
    rows = []
    for n in args.sizes:
        g = random_genomes(layout("snn"), n, np.random.default_rng(n))
        work = n * refs.shape[0] * refs.shape[1]
        tev("snn", g[:2], plant, refs[:, :20], 0.1, 3, device=args.device)  # warm-up
        t = time.perf_counter()
        want = base("snn", g, plant, refs, 0.1, 3)
        t_base = time.perf_counter() - t
        row: dict[str, Any] = {"genomes": n, "episodes": refs.shape[0], "steps": refs.shape[1],
                               "baseline": name, "baseline_s": t_base,
                               "baseline_gsteps_per_s": work / t_base}
        for dtype in ("float64", "float32"):
            dt_ = torch.float64 if dtype == "float64" else torch.float32
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            t = time.perf_counter()
            got = tev("snn", g, plant, refs, 0.1, 3, device=args.device, dtype=dt_)
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            s = time.perf_counter() - t
            row[f"torch_{dtype}_s"] = s
            row[f"torch_{dtype}_gsteps_per_s"] = work / s
            row[f"torch_{dtype}_vs_baseline"] = t_base / s
            row[f"torch_{dtype}_max_abs_diff"] = float(np.max(np.abs(got - want)))
        rows.append(row)
        print(f"N={n:>6} x R={refs.shape[0]} x T={refs.shape[1]}: {name} {t_base:.2f} s, "
              f"torch f64 {row['torch_float64_s']:.2f} s ({row['torch_float64_vs_baseline']:.2f}x"
              f", max diff {row['torch_float64_max_abs_diff']:.1e}), torch f32 "
              f"{row['torch_float32_s']:.2f} s ({row['torch_float32_vs_baseline']:.2f}x, max "
              f"diff {row['torch_float32_max_abs_diff']:.1e})", flush=True)
    return rows


def training_vs_evolution(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    from backends.torch.train import TrainConfig, train, write_run
    from evolve.config import EvolveConfig
    from evolve.runner import run as evolve_run

    res: dict[str, Any] = {}
    t = time.perf_counter()
    ecfg = EvolveConfig(controller="snn", populations=args.populations,
                        population=args.population,
                        generations=args.generations, seed=args.seed, checkpoint_every=0)
    evo = evolve_run(ecfg, out / "evolve", progress="none")
    res["evolution"] = {"wall_s": time.perf_counter() - t, "fitness": evo.fitness,
                        "waypoint_rmsae": evo.waypoint_rmsae, "engine": evo.engine,
                        "evaluations": args.populations * args.population
                        * (args.generations + 1),
                        "settings": f"{args.populations} populations x {args.population}, "
                                    f"{args.generations} generations"}
    print(f"evolution: {res['evolution']}", flush=True)
    for label, cfg in (
        ("bptt_random", TrainConfig(controller="snn", epochs=args.epochs, seed=args.seed,
                                    restarts=args.restarts, device=args.device)),
        ("bptt_finetune", TrainConfig(controller="snn", epochs=args.finetune_epochs,
                                      seed=args.seed, restarts=1, lr=0.002,
                                      init=str(out / "evolve" / "best.json"),
                                      device=args.device)),
    ):
        t = time.perf_counter()
        tr = train(cfg)
        write_run(tr, out / label, cfg)
        res[label] = {"wall_s": time.perf_counter() - t, "fitness": tr.fitness,
                      "initial_fitness": tr.initial_fitness,
                      "waypoint_rmsae": tr.waypoint_rmsae, "epoch": tr.epoch,
                      "episode_rollouts": cfg.epochs * cfg.restarts * cfg.episodes,
                      "settings": f"{cfg.epochs} epochs x {cfg.restarts} restarts x "
                                  f"{cfg.episodes} episodes, truncate {cfg.truncate}, "
                                  f"lr {cfg.lr}"}
        print(f"{label}: {res[label]}", flush=True)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="100,1000,10000")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--populations", type=int, default=5)
    ap.add_argument("--population", type=int, default=100)
    ap.add_argument("--generations", type=int, default=300)
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--finetune-epochs", type=int, default=30)
    ap.add_argument("--restarts", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: "
                    "torch's)")
    ap.add_argument("--skip-training", action="store_true")
    ap.add_argument("--out", default="out/bench-torch", help="run folders of part 2")
    ap.add_argument("--json", default=None, help="write all figures to this JSON file")
    args = ap.parse_args()
    args.sizes = [int(s) for s in args.sizes.split(",") if s]
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    info = {"command": " ".join(sys.argv), "device": args.device, "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(), "cpus": os.cpu_count(),
            "machine": platform.machine(),
            "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None}
    print(json.dumps(info), flush=True)
    report: dict[str, Any] = {"info": info, "throughput": throughput(args)}
    if not args.skip_training:
        report["training"] = training_vs_evolution(args, Path(args.out))
    if args.json:
        from nbcore.fileio import write_json

        write_json(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

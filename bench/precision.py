"""The evaluator's float32 lanes against float64 on evolved populations (issue 19): does
scoring in f32 change what the paper's GA selects?

    .venv/bin/python bench/precision.py [--seeds 0,1,2] [--generations 0,30,300] [--json OUT]

For each seed and generation count G, the paper's protocol (`EvolveConfig()`, 5 x 100, GA)
runs G generations in float64; its final candidates (hall of fame + population, 5 x 105) are
then scored in both precisions on 5 fresh training episodes (noise 0.1 m), and compared:
relative fitness difference (median, max), Spearman rank correlation, the same best
individual, the same hall of fame (top 5 per population, as a set), and the winners of
10 000 random tournaments of 4 (the GA's selection) per population. Last, the whole protocol
is run with `--precision f32` beside f64 from the same seed: its result scored in f64.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from typing import Any

# this folder holds a file named evolve.py: keep it from shadowing the evolve package
if sys.path and os.path.abspath(sys.path[0]) == os.path.dirname(os.path.abspath(__file__)):
    sys.path.pop(0)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402


def _ranks(x: np.ndarray) -> np.ndarray:
    r = np.empty(len(x))
    r[np.argsort(x, kind="stable")] = np.arange(len(x))
    return r


def compare(f64: np.ndarray, f32: np.ndarray, rng: np.random.Generator,
            hof: int = 5, tournaments: int = 10_000, size: int = 4) -> dict[str, Any]:
    """Selection agreement of two fitness vectors of one population (lower is better)."""
    ok = np.isfinite(f64) & np.isfinite(f32)
    rel = np.abs(f32[ok] - f64[ok]) / np.abs(f64[ok])
    rho = float(np.corrcoef(_ranks(f64), _ranks(f32))[0, 1])
    asp = rng.integers(0, len(f64), size=(tournaments, size))
    same = np.argmin(f64[asp], axis=1) == np.argmin(f32[asp], axis=1)
    return {"median_rel_diff": float(np.median(rel)), "max_rel_diff": float(rel.max()),
            "spearman": rho, "same_best": bool(np.argmin(f64) == np.argmin(f32)),
            "same_hof": set(np.argsort(f64)[:hof]) == set(np.argsort(f32)[:hof]),
            "tournaments_same_winner": float(same.mean()),
            "diverged_disagree": int(np.sum(np.isfinite(f64) != np.isfinite(f32)))}


def populations(seed: int, generations: int) -> dict[str, Any]:
    import backends.cpu as cpu
    from evolve import EvolveConfig, run
    from snnir import episode
    from snnir.genome import layout

    cfg = EvolveConfig(controller="snn", engine="rust", seed=seed, generations=generations)
    res = run(cfg, progress="none")
    lay = layout("snn")
    plant = episode.LinearPlant(-1.942617, 0.943260, -0.014989, 0.020243, 0.2)
    sc = episode.Scenario(plant, episode.training_references(1000 + seed, n_episodes=5), 0.1,
                          1000 + seed)
    rng = np.random.default_rng(seed)
    rows = []
    for f in res.finals:
        a = cpu.evaluate_population(lay, f.genomes, sc)
        b = cpu.evaluate_population(lay, f.genomes, sc, precision="f32")
        rows.append(compare(a, b, rng))
    keys = rows[0].keys()
    return {"seed": seed, "generations": generations, "per_population": rows,
            "all": {k: (all(r[k] for r in rows) if isinstance(rows[0][k], bool) else
                        float(np.max([r[k] for r in rows])) if k.startswith("max") else
                        float(np.mean([r[k] for r in rows]))) for k in keys}}


def protocol(seed: int) -> dict[str, Any]:
    """The paper's protocol in f64 and with `--precision f32` (engine rust-f32) from `seed`."""
    from evolve import EvolveConfig, run

    out: dict[str, Any] = {"seed": seed}
    for engine in ("rust", "rust-f32"):
        with tempfile.TemporaryDirectory() as d:
            t = time.perf_counter()
            res = run(EvolveConfig(controller="snn", engine=engine, seed=seed),
                      os.path.join(d, "run"), progress="none")
            out[engine] = {"wall_s": time.perf_counter() - t,
                           "waypoint_rmsae_f64": res.waypoint_rmsae,
                           "final_fitness": res.fitness, "genome": res.genome.tolist()}
    out["same_genome"] = out["rust"].pop("genome") == out["rust-f32"].pop("genome")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--generations", default="0,30,300")
    ap.add_argument("--no-protocol", action="store_true")
    ap.add_argument("--json", metavar="OUT.json")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    res: dict[str, Any] = {"load_1min": load, "populations": [
        populations(s, int(g)) for g in args.generations.split(",") for s in seeds]}
    if not args.no_protocol:
        res["protocol"] = [protocol(s) for s in seeds]
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        from pathlib import Path

        Path(args.json).write_text(text + "\n")


if __name__ == "__main__":
    main()

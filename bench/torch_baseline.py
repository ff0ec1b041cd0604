"""The authors' way of evaluating: the paper's SNN stepped one individual at a time in PyTorch.

The authors' code (PySNN on PyTorch) evaluates each individual separately, one network step
per Python iteration with small tensors: 1.6-1.9 s per 9000-step evaluation (about 190 us per
step). This module reproduces that approach with SPEC's semantics, so that every benchmark can
run it side by side with the Rust evaluator in the same process:

    .venv/bin/python bench/torch_baseline.py --individuals 3 --steps 750

`evaluate(genome, plant, reference, noise)` returns the RMSAE of one closed-loop episode and
equals `snnir.episode` to float precision (tests check it).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np


class TorchSNN:
    """One SNN individual as PyTorch tensors, stepped one time step per call."""

    def __init__(self, genome: np.ndarray, edges: Any = None, u_max: float = 3.3,
                 dtype: Any = None) -> None:
        import torch

        from snnir.genome import layout
        from snnir.nodes import PAPER_EDGES

        self.torch = torch
        dtype = dtype or torch.float64
        p = layout("snn").unpack(genome)
        t = {k: torch.tensor(v, dtype=dtype) for k, v in p.items()}
        self.edges = torch.tensor(PAPER_EDGES if edges is None else edges, dtype=dtype)
        self.w, self.theta = t["w_in"], t["theta"]
        self.tau_v, self.alpha_v = t["tau_v"], t["alpha_v"]
        self.tau_t, self.alpha_t, self.w_out = t["tau_t"], t["alpha_t"], t["w_out"]
        self.u_max = u_max
        self.v = torch.zeros_like(self.theta)
        self.x = torch.zeros_like(self.theta)
        self.spikes_in = torch.zeros(self.w.shape[1], dtype=dtype)

    def step(self, error: float) -> float:
        torch = self.torch
        e = torch.tensor(error, dtype=self.edges.dtype)
        # Position coding as a one-hot input spike vector (as PySNN's input layer does).
        j = int(torch.searchsorted(self.edges, e, right=True))
        s_in = torch.zeros_like(self.spikes_in)
        s_in[j] = 1.0
        self.v = self.tau_v * self.v + self.alpha_v * (self.w @ s_in)
        z = self.v >= self.theta
        self.v = torch.where(z, torch.zeros_like(self.v), self.v)
        self.x = self.tau_t * self.x + self.alpha_t * z.to(self.x.dtype)
        return float(self.u_max * torch.tanh(torch.dot(self.w_out, self.x)))


def evaluate(genome: np.ndarray, plant: Any, reference: np.ndarray, noise: np.ndarray) -> float:
    """RMSAE of one closed-loop episode (SPEC section 5), one individual, one step at a time."""
    net = TorchSNN(genome)
    h = h_prev = u_prev = 0.0
    sq = 0.0
    for k in range(reference.shape[0]):
        e = reference[k] - (h + noise[k])
        u = net.step(e)
        sq += (reference[k] - h) ** 2
        h, h_prev = -plant.d1 * h - plant.d2 * h_prev + plant.n1 * u + plant.n2 * u_prev, h
        u_prev = u
    return float(np.sqrt(sq / reference.shape[0]))


def steps_per_second(individuals: int = 3, steps: int = 750, seed: int = 0) -> dict[str, float]:
    """Time the per-individual loop on `individuals` random genomes of one episode."""
    import torch

    from snnir.episode import LinearPlant, training_references
    from snnir.genome import layout, random_genomes
    from snnir.noise import episode_noise

    torch.set_num_threads(1)
    plant = LinearPlant(-1.942617, 0.943260, -0.014989, 0.020243)
    refs = training_references(seed)[0, :steps]
    noise = episode_noise(seed, 1, steps, 0.1)[0]
    genomes = random_genomes(layout("snn"), individuals, np.random.default_rng(seed))
    evaluate(genomes[0], plant, refs[:10], noise[:10])  # warm-up
    t0 = time.perf_counter()
    for g in genomes:
        evaluate(g, plant, refs, noise)
    dt = time.perf_counter() - t0
    n = individuals * steps
    return {"steps": n, "seconds": dt, "steps_per_s": n / dt, "us_per_step": 1e6 * dt / n}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--individuals", type=int, default=3)
    ap.add_argument("--steps", type=int, default=750)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    r = steps_per_second(args.individuals, args.steps)
    if args.json:
        print(json.dumps(r))
    else:
        print(f"torch per-individual loop: {r['us_per_step']:.1f} us per network step "
              f"({r['steps_per_s']:.0f} steps/s, {r['steps']} steps)")


if __name__ == "__main__":
    main()

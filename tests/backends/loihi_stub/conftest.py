"""Factories for the Lava backend's tests: random genomes, and batches that share processes.

Lava 0.10 runs every process as an OS process and costs about 0.15-0.3 ms per process and step
here, and a random genome needs one LIF process per hidden neuron (every neuron has its own
decay and threshold). To run 20 random genomes x 1000 steps in one graph, `tied_genomes` draws
random genomes whose hidden neuron i has the same tau_v, theta, alpha_v, tau_t and row
maximum |w_in| in every genome of the batch (all else random: the weight pattern and signs,
alpha_t, w_out), so that the float and the fixed compilers both merge neuron i of all 20
networks into one LIF process. `random_genomes` (nothing tied) covers the general layout.
"""

from __future__ import annotations

import numpy as np
import pytest

import snnir
from snnir.genome import layout, random_genomes


def tied_genomes(n: int, seed: int, n_hidden: int = 5, n_inputs: int = 10) -> np.ndarray:
    lay = layout("snn", edges=np.linspace(-0.4, 0.4, n_inputs - 1), hidden=n_hidden)
    rng = np.random.default_rng(seed)
    g = random_genomes(lay, n, rng)
    sl = lay.slices()
    shared = random_genomes(lay, 1, rng)[0]
    for name in ("theta", "tau_v", "alpha_v", "tau_t"):
        g[:, sl[name]] = shared[sl[name]]
    w = g[:, sl["w_in"]].reshape(n, n_hidden, n_inputs)
    w[:, :, 0] = np.abs(w[:, :, 0])            # mixed signs in every row
    w[:, :, 1] = -np.abs(w[:, :, 1])
    row_max = rng.uniform(1.0, 5.0, size=n_hidden)
    w = w / np.max(np.abs(w), axis=2, keepdims=True) * row_max[None, :, None]
    g[:, sl["w_in"]] = w.reshape(n, -1)
    return g


@pytest.fixture
def make_nets():
    """make_nets(n, seed, tied=False) -> list of float SNNs (paper layout 10-5-1)."""
    def make(n: int, seed: int, tied: bool = False) -> list[snnir.Network]:
        g = tied_genomes(n, seed) if tied else random_genomes(
            layout("snn"), n, np.random.default_rng(seed))
        return [snnir.from_genome("snn", row) for row in g]
    return make


@pytest.fixture
def make_errors():
    """make_errors(B, T, seed): errors that visit every encoder bin (random walk + noise)."""
    def make(b: int, t: int, seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        walk = np.cumsum(rng.normal(0.0, 0.08, size=(b, t)), axis=1)
        return np.clip(walk, -1.5, 1.5) + rng.normal(0.0, 0.2, size=(b, t))
    return make

"""SPEC's closed-loop episode, executed by the reference: controller, linear plant, noise.

    h_0 = h_{-1} = 0,  u_{-1} = u_{-2} = 0
    e_k     = h_ref[k] - (h_k + n_k)                    n_k = std * gauss(seed, episode, k)
    u_k     = controller(e_k)
    h_{k+1} = -d1 h_k - d2 h_{k-1} + n1 u_k + n2 u_{k-1}
    RMSAE   = sqrt(mean_k (h_ref[k] - h_k)^2),  k = 0 .. T-1

`references[R, T]` is R separate episodes (controllers reset between them); the fitness of a
network is the mean RMSAE over its episodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from snnir.genome import from_genome
from snnir.network import Network
from snnir.noise import episode_noise
from snnir.reference import Batch


@dataclass(frozen=True)
class LinearPlant:
    """h_k = -d1 h_{k-1} - d2 h_{k-2} + n1 u_{k-1} + n2 u_{k-2}, one step per dt seconds."""

    d1: float
    d2: float
    n1: float
    n2: float
    dt: float = 0.2

    def step(self, h: Any, h_prev: Any, u: Any, u_prev: Any) -> Any:
        """h_{k+1} from (h_k, h_{k-1}, u_k, u_{k-1}), in SPEC's order of operations."""
        return -self.d1 * h - self.d2 * h_prev + self.n1 * u + self.n2 * u_prev

    @classmethod
    def double_integrator(cls, a1: float, a2: float, dt: float = 0.2) -> LinearPlant:
        """The paper's eq. (8): h = (a1 z^-1 + a2 z^-2) / (1 - 2 z^-1 + z^-2) u."""
        return cls(-2.0, 1.0, a1, a2, dt)


def as_references(references: Any) -> np.ndarray:
    r = np.asarray(references, dtype=np.float64)
    if r.ndim == 1:
        r = r[None, :]
    if r.ndim != 2 or r.shape[1] == 0:
        raise ValueError(f"references must be (episodes, steps), got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("references must be finite")
    return r


def run_batch(batch: Batch, plant: LinearPlant, references: Any, noise_std: float, seed: int,
              *, record: bool = False) -> dict[str, np.ndarray]:
    """Closed-loop episodes of a batch of B networks: `rmsae` (B, R), and with `record`
    `h` (B, R, T) true altitude, `altitude` (B, R, T) measured, `u` (B, R, T)."""
    refs = as_references(references)
    n_ep, n_steps = refs.shape
    noise = episode_noise(seed, n_ep, n_steps, noise_std)
    b = batch.size
    rmsae = np.empty((b, n_ep))
    out: dict[str, np.ndarray] = {}
    if record:
        out = {k: np.empty((b, n_ep, n_steps)) for k in ("h", "altitude", "u")}
    for r in range(n_ep):
        batch.reset()
        h = np.zeros(b)
        h_prev = np.zeros(b)
        u_prev = np.zeros(b)
        sq = np.zeros(b)
        for k in range(n_steps):
            measured = h + noise[r, k]
            e = refs[r, k] - measured
            u = batch.step(e)
            d = refs[r, k] - h
            sq = sq + d * d
            if record:
                out["h"][:, r, k] = h
                out["altitude"][:, r, k] = measured
                out["u"][:, r, k] = u
            h, h_prev = plant.step(h, h_prev, u, u_prev), h
            u_prev = u
        rmsae[:, r] = np.sqrt(sq / n_steps)
    out["rmsae"] = rmsae
    return out


def run_episodes(net: Network, plant: LinearPlant, references: Any, noise_std: float = 0.0,
                 seed: int = 0, *, record: bool = True) -> dict[str, np.ndarray]:
    """Closed-loop episodes of one network: `rmsae` (R,), and `h`, `altitude`, `u` (R, T)."""
    _check_dt(net, plant)
    res = run_batch(Batch([net]), plant, references, noise_std, seed, record=record)
    return {k: v[0] for k, v in res.items()}


def evaluate_population(kind: str, genomes: Any, plant: LinearPlant, references: Any,
                        noise_std: float, seed: int, *, per_episode: bool = False,
                        **net_opts: Any) -> np.ndarray:
    """Fitness of each genome: mean RMSAE over the episodes (or (N, R) with `per_episode`).

    The reference population evaluator: the Rust `evaluate_population` must equal it."""
    g = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    nets = [from_genome(kind, row, dt=plant.dt, **net_opts) for row in g]
    res = run_batch(Batch(nets), plant, references, noise_std, seed)["rmsae"]
    return res if per_episode else res.mean(axis=1)


def _check_dt(net: Network, plant: LinearPlant) -> None:
    if abs(net.dt - plant.dt) > 1e-12:
        raise ValueError(f"the network's dt ({net.dt} s) differs from the plant's ({plant.dt} s)")


def training_references(seed: int, *, n_setpoints: int = 10, hold_s: float = 15.0,
                        dt: float = 0.2, low: float = 0.0, high: float = 3.0,
                        n_episodes: int = 1) -> np.ndarray:
    """The paper's training schedule: `n_setpoints` uniform set-points in [low, high], each held
    `hold_s` seconds, as one continuous episode (750 steps at 5 Hz); (n_episodes, T)."""
    rng = np.random.Generator(np.random.PCG64(seed))
    steps = int(round(hold_s / dt))
    pts = rng.uniform(low, high, size=(n_episodes, n_setpoints))
    return np.repeat(pts, steps, axis=1)


def waypoint_references(waypoints: Any = (3.0, 2.0, 1.0, 2.5, 1.5), hold_s: float = 60.0,
                        dt: float = 0.2) -> np.ndarray:
    """The paper's evaluation schedule: each waypoint held `hold_s` seconds; (1, T)."""
    steps = int(round(hold_s / dt))
    return np.repeat(np.asarray(waypoints, dtype=np.float64), steps)[None, :]

"""Shared helpers of the blimp tests: synthetic teleoperation logs."""

from __future__ import annotations

import numpy as np

from blimp.model import Plant


def teleop_input(n: int, dt: float, rng: np.random.Generator, amp: float = 2.0) -> np.ndarray:
    """Piecewise-constant commands held 3-20 s, like a pilot's (exciting, persistent)."""
    u = np.zeros(n)
    k = 0
    while k < n:
        length = max(1, int(rng.uniform(3.0, 20.0) / dt))
        u[k:k + length] = rng.uniform(-amp, amp)
        k += length
    return u


def synthetic_log(plant: Plant, seconds: float = 600.0, noise: float = 0.1, seed: int = 1,
                  op: float = 1.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = int(round(seconds / plant.dt))
    u = teleop_input(n, plant.dt, rng)
    h = op + plant.simulate(u) + noise * rng.normal(size=n)
    return np.arange(n) * plant.dt, u, h

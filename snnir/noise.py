"""SPEC's measurement noise: a counter-based Gaussian keyed by (seed, episode, step).

Stateless, so any evaluator (numpy, Rust, torch, one individual or a whole population) draws
the same n_k for the same key, and every individual of a generation sees the same noise
(common random numbers). Definition (all integer arithmetic modulo 2**64):

    mix(x)   = splitmix64 finalizer of x + 0x9E3779B97F4A7C15
    base     = mix(mix(seed) + episode)
    b1, b2   = mix(base + 2k), mix(base + 2k + 1)
    u1       = ((b1 >> 11) + 1) * 2**-53          in (0, 1]
    u2       = (b2 >> 11) * 2**-53                in [0, 1)
    gauss    = sqrt(-2 ln u1) * cos(2 pi u2)      (Box-Muller)
    n_k      = std * gauss

The integer part is exact everywhere; ln and cos come from the platform's libm, so values
agree across implementations to a few ulp.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_TWO53 = 2.0**-53


def _mix(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def mix64(x: int) -> int:
    """The splitmix64 mix of one integer (the building block, for tests and other ports)."""
    return int(_mix(np.asarray(x % 2**64, dtype=np.uint64)))


def gaussian(seed: int, episode: int | np.ndarray, steps: int | np.ndarray) -> np.ndarray:
    """Standard normal values for (seed, episode, k); broadcasts episode against steps."""
    s = np.asarray(seed % 2**64, dtype=np.uint64)
    ep = np.asarray(episode, dtype=np.int64).astype(np.uint64)
    k2 = np.asarray(steps, dtype=np.int64).astype(np.uint64) * np.uint64(2)
    with np.errstate(over="ignore"):
        base = _mix(_mix(s) + ep)
        if base.ndim:
            base = base[..., None]
        b1 = _mix(base + k2)
        b2 = _mix(base + k2 + np.uint64(1))
    u1 = ((b1 >> np.uint64(11)).astype(np.float64) + 1.0) * _TWO53
    u2 = (b2 >> np.uint64(11)).astype(np.float64) * _TWO53
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def episode_noise(seed: int, n_episodes: int, n_steps: int, std: float) -> np.ndarray:
    """The noise of R episodes of T steps: array (R, T), `std` times SPEC's Gaussian."""
    if std == 0:
        return np.zeros((n_episodes, n_steps))
    return std * gaussian(seed, np.arange(n_episodes), np.arange(n_steps))


def stream_seed(seed: int, stream: int) -> int:
    """The seed of an independent stream of a run: mix(mix(seed) ^ stream) (integers mod 2**64).

    Other draws of an episode than the measurement noise (radar errors, dropouts, plant
    parameters: `snnir.flight`) each use their own stream number, so turning one on never moves
    another's values; stream 0 is not used (the measurement noise keys on `seed` itself)."""
    return mix64(mix64(seed) ^ (int(stream) % 2**64))


def uniform(seed: int, episode: int | np.ndarray, steps: int | np.ndarray) -> np.ndarray:
    """Uniform values in [0, 1) for (seed, episode, k): (mix(base + k) >> 11) * 2**-53, with
    `base = mix(mix(seed) + episode)` as for `gaussian`; broadcasts episode against steps."""
    s = np.asarray(seed % 2**64, dtype=np.uint64)
    ep = np.asarray(episode, dtype=np.int64).astype(np.uint64)
    k = np.asarray(steps, dtype=np.int64).astype(np.uint64)
    with np.errstate(over="ignore"):
        base = _mix(_mix(s) + ep)
        if base.ndim:
            base = base[..., None]
        b = _mix(base + k)
    return (b >> np.uint64(11)).astype(np.float64) * _TWO53

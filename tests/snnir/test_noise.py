"""SPEC's counter-based Gaussian, checked against its definition written out in plain Python."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from snnir.noise import episode_noise, gaussian, mix64

MASK = 2**64 - 1


def mix_py(x: int) -> int:
    z = (x + 0x9E3779B97F4A7C15) & MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def gauss_py(seed: int, r: int, k: int) -> float:
    base = mix_py((mix_py(seed) + r) & MASK)
    b1 = mix_py((base + 2 * k) & MASK)
    b2 = mix_py((base + 2 * k + 1) & MASK)
    u1 = ((b1 >> 11) + 1) * 2.0**-53
    u2 = (b2 >> 11) * 2.0**-53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def test_splitmix_first_output() -> None:
    assert mix64(0) == 0xE220A8397B1DCDAF == mix_py(0)


@given(st.integers(0, 2**64 - 1), st.integers(0, 1000), st.integers(0, 10**6))
def test_matches_definition(seed: int, r: int, k: int) -> None:
    assert abs(float(gaussian(seed, r, k)) - gauss_py(seed, r, k)) <= 1e-12


def test_shape_and_statistics() -> None:
    z = episode_noise(42, 4, 50_000, 0.1)
    assert z.shape == (4, 50_000)
    assert abs(z.mean()) < 0.002 and abs(z.std() - 0.1) < 0.002
    assert np.array_equal(z[2], episode_noise(42, 3, 50_000, 0.1)[2])  # keyed, not sequential
    assert not np.array_equal(z[0], z[1])
    assert np.all(episode_noise(1, 2, 10, 0.0) == 0)

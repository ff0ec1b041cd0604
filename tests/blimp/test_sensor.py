"""The radar model: SPEC's noise, delay, dropouts, outliers."""

from __future__ import annotations

import numpy as np
import pytest

from blimp.sensor import SensorConfig, SensorModel
from nbcore.errors import UserError
from snnir.noise import episode_noise


def test_gaussian_only_is_spec_noise() -> None:
    s = SensorModel(SensorConfig(noise_std=0.1), seed=7)
    noise = s.noise(2, 50)
    assert np.array_equal(noise, episode_noise(7, 2, 50, 0.1))
    assert [s.measure(1.0, n) for n in noise[0]] == [1.0 + n for n in noise[0]]


def test_delay() -> None:
    s = SensorModel(SensorConfig(noise_std=0.0, delay_steps=2))
    out = [s.measure(h, 0.0) for h in (1.0, 2.0, 3.0, 4.0, 5.0)]
    assert out == [1.0, 1.0, 1.0, 2.0, 3.0]


def test_dropouts_hold_and_outliers_stay_in_range() -> None:
    s = SensorModel(SensorConfig(noise_std=0.0, dropout_p=0.5, outlier_p=0.2), seed=1)
    h = np.linspace(0, 3, 400)
    out = np.array([s.measure(x, 0.0) for x in h])
    assert s.dropped > 100 and s.outliers > 20
    clean = np.isclose(out, h)
    assert np.all((out >= 0) & (out <= 4))
    # a dropped step repeats the previous reading
    repeats = np.sum(out[1:] == out[:-1])
    assert repeats >= s.dropped
    assert clean.sum() > 100
    s.reset(0)
    again = np.array([s.measure(x, 0.0) for x in h])
    assert np.array_equal(out, again)          # reproducible per (seed, episode)


def test_validation() -> None:
    with pytest.raises(UserError):
        SensorConfig(dropout_p=1.5)
    with pytest.raises(UserError):
        SensorConfig(noise_std=-1)

from __future__ import annotations

import numpy as np
import pytest

from radar.frames import RadarParams
from radar.simulate import Scene, simulate_recording


@pytest.fixture(scope="session")
def params() -> RadarParams:
    return RadarParams()


def _clean_scene(**kw) -> Scene:
    """One point scatterer, no noise floor to speak of, no clutter, no ADC."""
    base = dict(n_scatterers=1, footprint_deg=1e-6, multipath_db=None, clutter=(),
                dc_codes=0.0, noise_codes=1e-6, adc=False, snr_db=120.0)
    base.update(kw)
    return Scene(**base)


def _background_for(params: RadarParams, scene: Scene, n: int = 60) -> np.ndarray:
    cal = simulate_recording(params, scene.without_floor(), np.ones(n), np.zeros(n), seed=99)
    return cal.iq.mean(axis=(0, 2))


@pytest.fixture(scope="session")
def clean_scene():
    return _clean_scene


@pytest.fixture(scope="session")
def background_for():
    return _background_for

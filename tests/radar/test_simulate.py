from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from radar.frames import C
from radar.simulate import FrameSimulator, Scene, altitude_profile


@settings(max_examples=30, deadline=None)
@given(r=st.floats(0.2, 20.0))
def test_beat_frequency_matches_2SR_over_c(params, clean_scene, r):
    sim = FrameSimulator(params, clean_scene())
    x = sim.frame(r, 0.0, np.random.default_rng(0))[0, 0].astype(np.complex128)
    # the phase advances by 2 pi f_b / fs per sample: f_b from the mean phase increment
    f_meas = np.angle(np.sum(x[1:] * np.conj(x[:-1]))) * params.fs / (2 * np.pi)
    f_true = 2 * params.slope * r / C
    assert abs(f_meas - f_true) < 1e-3 * params.fs / params.n_samples
    assert np.isclose(params.beat_frequency(r), f_true)


@settings(max_examples=20, deadline=None)
@given(v=st.floats(-2.0, 2.0))
def test_doppler_phase_over_chirps(params, clean_scene, v):
    sim = FrameSimulator(params, clean_scene())
    x = sim.frame(1.5, v, np.random.default_rng(0))[0, :, 0].astype(np.complex128)
    dphi = np.angle(np.sum(x[1:] * np.conj(x[:-1])))
    expected = 4 * np.pi * v * params.prt / params.wavelength   # receding: phase grows
    assert abs(np.angle(np.exp(1j * (dphi - expected)))) < 0.05


def test_snr_is_per_complex_sample(params):
    scene = Scene(snr_db=3.0, multipath_db=None, clutter=(), dc_codes=0.0, adc=False)
    sim = FrameSimulator(params, scene)
    rng = np.random.default_rng(1)
    noise = FrameSimulator(params, Scene(floor=False, clutter=(), dc_codes=0.0, adc=False))
    x = np.stack([sim.frame(2.0, 0.0, rng) for _ in range(20)])
    n = np.stack([noise.frame(2.0, 0.0, rng) for _ in range(20)])
    p_sig = np.mean(np.abs(x) ** 2) - np.mean(np.abs(n) ** 2)
    assert abs(10 * np.log10(p_sig / np.mean(np.abs(n) ** 2)) - 3.0) < 0.3


def test_adc_is_12_bit_integer_codes(params):
    sim = FrameSimulator(params, Scene(snr_db=60.0))
    x = sim.frame(1.0, 0.0, np.random.default_rng(2))
    assert np.all(x.real == np.round(x.real)) and np.all(x.imag == np.round(x.imag))
    assert x.real.min() >= -2048 and x.real.max() <= 2047      # clipped at the rails


def test_scatterers_per_rx_phase_differs(params):
    sim = FrameSimulator(params, Scene(snr_db=40.0, clutter=(), dc_codes=0.0, adc=False))
    x = sim.frame(1.0, 0.0, np.random.default_rng(3))
    assert abs(np.angle(np.vdot(x[0], x[1]))) > 1e-3


def test_altitude_profile_moves_at_climb_rate():
    t, h, v = altitude_profile([1.0, 2.0], dwell=2.0, climb_rate=0.5, frame_period=0.1)
    assert h[0] == 1.0 and abs(h[-1] - 2.0) < 1e-9
    assert np.max(np.abs(np.diff(h) / np.diff(t))) <= 0.5 + 1e-9
    assert t[-1] > 2.0 + 2.0 + 2.0 - 0.2

"""The uncalibrated path's fast steps equal the plain ones they replace (to rounding).

`_maps` (both power maps from two matrix products) against the FFT map of the frame with the
near range projected out, or less the background; `_summed` against the derotated sum of the
frame less the background; `_quality_many` (both fits at once, one solve) against `_quality`
(one fit, its Gram matrix with the weights); the tone search's criterion against a direct
least-squares fit. Frames and fit frequencies are drawn by hypothesis.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from radar.frames import RadarParams
from radar.pipeline import AltitudePipeline, PipelineConfig

PARAMS = RadarParams()
CONFIGS = {
    "default": PipelineConfig(),
    "no multipath, no near range": PipelineConfig(multipath=False, near_rank=0),
}
PIPES = {name: AltitudePipeline(PARAMS, cfg, background="self") for name, cfg in CONFIGS.items()}


def _frame(seed: int, scale: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    shape = (PARAMS.n_rx, PARAMS.n_chirps, PARAMS.n_samples)
    return (scale * (rng.normal(size=shape) + 1j * rng.normal(size=shape))).astype(np.complex64)


def _close(a, b, rtol=1e-9, atol=0.0) -> None:
    np.testing.assert_allclose(a, b, rtol=rtol, atol=atol)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31), scale=st.floats(0.1, 1e3), with_bg=st.booleans())
def test_maps_equal_the_fft_maps(seed, scale, with_bg):
    pipe = PIPES["default"]
    iq = _frame(seed, scale)
    bg = _frame(seed + 1, scale)[:, 0].astype(complex) if with_bg else None
    pms = pipe._maps(pipe._chirps(iq), near=True, far=True, bg=bg)
    x = iq.astype(complex)
    near = x - (x @ pipe._near_l) @ pipe._near_r           # the weighted projection
    far = x if bg is None else x - bg[:, None, :]
    for pm, ref in zip(pms, (pipe._power_map(near), pipe._power_map(far))):
        _close(pm, ref, rtol=1e-9, atol=1e-12 * ref.max())


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31), v=st.floats(-1.5, 1.5), with_bg=st.booleans())
def test_summed_equals_the_derotated_sum(seed, v, with_bg):
    pipe = PIPES["default"]
    iq = _frame(seed, 10.0)
    bg = _frame(seed + 1, 10.0)[:, 0].astype(complex) if with_bg else None
    ys, sums = pipe._summed(pipe._chirps(iq), [v, -v], [None, bg])
    derot = np.exp(-2j * np.pi * (2 * v / PARAMS.wavelength) * pipe._chirp_t)
    _close(ys[0], np.einsum("rcn,c->rn", iq.astype(complex), derot), atol=1e-12 * scale_of(ys))
    x = iq.astype(complex) - (0 if bg is None else bg[:, None, :])
    _close(ys[1], np.einsum("rcn,c->rn", x, derot.conj()), atol=1e-12 * scale_of(ys))
    _close(sums, [derot.sum(), derot.conj().sum()])


def scale_of(x: np.ndarray) -> float:
    return float(np.abs(x).max())


@pytest.mark.parametrize("name", sorted(CONFIGS))
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), bins=st.tuples(st.floats(1.5, 21.0), st.floats(1.5, 21.0)),
       noise=st.floats(0.3, 3.0), both=st.sampled_from([(True,), (False,), (True, False)]))
def test_quality_many_equals_quality(name, seed, bins, noise, both):
    pipe = PIPES[name]
    rng = np.random.default_rng(seed)
    n = PARAMS.n_samples
    fs = [b * pipe.bin_hz for b in bins[: len(both)]]
    # a floor (and its echo) at f, the near range's clutter and noise
    ys = np.empty((len(both), PARAMS.n_rx, n), complex)
    for i, f in enumerate(fs):
        tone = np.exp(2j * np.pi * f / PARAMS.fs * np.arange(n))
        amp = rng.normal(size=(PARAMS.n_rx, 3)) + 1j * rng.normal(size=(PARAMS.n_rx, 3))
        ys[i] = 30 * amp[:, :1] * tone + 10 * amp[:, 1:2] * tone ** 2 + 20 * amp[:, 2:] + \
            rng.normal(size=(PARAMS.n_rx, n)) + 1j * rng.normal(size=(PARAMS.n_rx, n))
    searches = [((np.sort(rng.uniform(0, 2 * f, 8)), rng.uniform(0, 1e5, 8)), 9e4) for f in fs]
    noises = [noise / pipe._noise_to_y] * len(both)   # y's noise variance per sample
    fast = pipe._quality_many(ys, fs, noises, both, searches)
    for y, f, nz, near, sr, got in zip(ys, fs, noises, both, searches, fast):
        ref = pipe._quality(y.T, f, nz, near, sr)
        assert got.range_sd == pytest.approx(ref.range_sd, rel=1e-7)
        # energy ratios in dB: compared as ratios (a joint fit leaves ~0 in the near range)
        for key in ("near_db", "residual_db", "near_excess_db", "near_ac_db"):
            a, b = 10 ** (getattr(got, key) / 10), 10 ** (getattr(ref, key) / 10)
            assert abs(a - b) <= 1e-6 * max(1.0, b), (key, a, b)
        _close(got.floor_model, ref.floor_model, rtol=1e-7, atol=1e-7 * scale_of(ref.floor_model))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), near=st.booleans())
def test_search_criterion_is_the_least_squares_energy(seed, near):
    """J(f) = the energy the basis at f explains less what the fixed columns explain (the
    criterion the search maximises, from its orthonormalised tables)."""
    pipe = PIPES["default"]
    search = pipe._search[near]
    rng = np.random.default_rng(seed)
    y = rng.normal(size=(PARAMS.n_rx, PARAMS.n_samples)) + \
        1j * rng.normal(size=(PARAMS.n_rx, PARAMS.n_samples))
    y2 = np.empty((2 * PARAMS.n_rx, PARAMS.n_samples), complex)
    y2[:PARAMS.n_rx] = y.conj()
    y2[PARAMS.n_rx:] = 1j * y.conj()
    yr = np.ascontiguousarray(y2.view(np.float64).T)
    # beyond the near range and a resolution cell, where the fit's ridge (which keeps f -> 0
    # solvable) is far below the data
    lo = int(rng.integers(np.searchsorted(search.f, PARAMS.beat_frequency(1.2)),
                          len(search.f) - 10))
    _, j_all, _ = search._crit(search.q, lo, lo + 5, yr)
    fixed = pipe._near if near else np.zeros((PARAMS.n_samples, 0))

    def explained(a: np.ndarray) -> float:
        if not a.shape[1]:
            return 0.0
        theta = np.linalg.lstsq(a, y.T, rcond=None)[0]
        return float(np.sum(np.abs(a @ theta) ** 2))

    for i, j in enumerate(j_all):
        ph = np.exp(2j * np.pi * search.f[lo + i] / PARAMS.fs * np.arange(PARAMS.n_samples))
        a = np.column_stack([ph, ph ** 2, fixed])
        assert j == pytest.approx(explained(a) - explained(fixed), rel=1e-6)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), f_bin=st.floats(1.0, 10.0), echo=st.floats(0.0, 4.0))
def test_half_range_check_is_the_plain_rule(seed, f_bin, echo):
    """The wide search's half-range flag (a loop over the coarse points near f/2) is the rule
    over the whole coarse grid, as masks: a point within a padded bin of f/2 that the
    multipath rule ruled out, better than the best, whose floor is at least _HALF_FLOOR of
    its echo. Frames: a floor at f and an echo at 2f up to 4x as strong, and noise."""
    from radar.pipeline import _COARSE_STEP, _FIT_OVERSAMPLE, _HALF_FLOOR, _ToneSearch

    pipe = PIPES["default"]
    search = pipe._search[True]
    rng = np.random.default_rng(seed)
    n, rx = PARAMS.n_samples, PARAMS.n_rx
    tone = np.exp(2j * np.pi * f_bin * pipe.bin_hz / PARAMS.fs * np.arange(n))
    amp = rng.normal(size=(rx, 2)) + 1j * rng.normal(size=(rx, 2))
    y = 20 * amp[:, :1] * tone + 20 * echo * amp[:, 1:] * tone ** 2 + \
        rng.normal(size=(rx, n)) + 1j * rng.normal(size=(rx, n))
    yr = _ToneSearch.real_form(y[None])[0]
    f_coarse = 2 * f_bin * pipe.bin_hz          # the map's peak may be the echo
    f_best, _, ji, half = search.run(yr, f_coarse, wide=True)
    i0 = int(round((f_coarse - search.f_start) / search.step))
    top = -(-min(i0 + _FIT_OVERSAMPLE + 1, len(search.f)) // _COARSE_STEP)
    jc, jc_all, e = search._crit(search.q_coarse, 0, top, yr)
    fc = search.f[: top * _COARSE_STEP: _COARSE_STEP]
    k = np.flatnonzero((np.abs(fc - f_best / 2) <= search.half_tolerance)
                       & ~np.isfinite(jc) & (jc_all > ji))
    assert half == bool(np.any(e[k, 2] - e[k, 1] > _HALF_FLOOR * search.mp_max * e[k, 2]))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), s2=st.floats(0.0, 1e4), empty=st.booleans())
def test_search_half_is_the_plain_selection(seed, s2, empty):
    """`_search_half` (masked reductions) is the half width of the selected frequencies."""
    pipe = PIPES["default"]
    rng = np.random.default_rng(seed)
    fq, jq = rng.uniform(0, 5e4, 40), rng.uniform(0, 1e5, 40)
    best = 2e5 if empty else float(jq.max())
    f = float(rng.uniform(0, 5e4))
    sel = fq[jq >= best - 4.5 * s2 * pipe._w2_share]
    want = 0.5 * (max(f, sel.max()) - min(f, sel.min()) + pipe._fit_step) if len(sel) else \
        0.5 * pipe._fit_step
    assert pipe._search_half(((fq, jq), best), f, s2) == want

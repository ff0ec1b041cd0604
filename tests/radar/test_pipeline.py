from __future__ import annotations

import numpy as np
import pytest

from nbcore.errors import UserError
from radar.pipeline import AltitudePipeline, PipelineConfig, authors_range, cfar_scale
from radar.simulate import Scene, simulate_recording


def _errors(params, scene, lo, hi, n, cfg=None, seed=0, background_for=None):
    rng = np.random.default_rng(seed)
    r = rng.uniform(lo, hi, n)
    v = rng.uniform(-0.3, 0.3, n)
    rec = simulate_recording(params, scene, r, v, seed=seed + 1)
    bg = background_for(params, scene) if background_for else None
    pipe = AltitudePipeline(params, cfg, bg)
    dets = [pipe.process(f) for f in rec.iq]
    ok = np.array([d.valid for d in dets])
    est = np.array([d.range for d in dets])
    return est - r, ok, dets, v, rec


def test_accuracy_at_minus_5_db_over_0_8_to_4_m(params, background_for):
    err, ok, *_ = _errors(params, Scene(snr_db=-5.0), 0.8, 4.0, 80,
                          background_for=background_for)
    assert ok.mean() >= 0.95
    assert np.sqrt(np.mean(err[ok] ** 2)) < 0.035


def test_accuracy_short_range_with_calibration(params, background_for):
    err, ok, *_ = _errors(params, Scene(snr_db=10.0), 0.3, 0.8, 40, seed=3,
                          background_for=background_for)
    assert ok.mean() >= 0.95
    assert np.sqrt(np.mean(err[ok] ** 2)) < 0.04


def test_velocity_sign_and_size(params, clean_scene):
    _, ok, dets, v, _ = _errors(params, clean_scene(snr_db=20.0), 1.0, 3.0, 20, seed=5)
    vel = np.array([d.velocity for d in dets])
    assert ok.all()
    assert np.max(np.abs(vel - v)) < 0.1


def test_clean_point_target_is_sub_millimetre(params, clean_scene, background_for):
    err, ok, *_ = _errors(params, clean_scene(snr_db=40.0), 0.3, 4.0, 20, seed=7,
                          background_for=background_for)
    assert ok.all() and np.max(np.abs(err)) < 1e-3


def test_clean_point_target_without_background_is_within_its_range_sd(params, clean_scene):
    # no background: the near-range components are fitted with the floor, which costs a
    # floor within a resolution cell of them some of its accuracy, and range_sd says so
    err, ok, dets, *_ = _errors(params, clean_scene(snr_db=40.0), 0.3, 4.0, 30, seed=7)
    sd = np.array([d.range_sd for d in dets])
    assert ok[np.array([d.estimate for d in dets]) > 0.8].all()
    assert np.all(np.abs(err[ok]) <= np.maximum(3 * sd[ok], 1e-3))


def test_authors_method_is_bin_quantized(params, clean_scene):
    rec = simulate_recording(params, clean_scene(), np.array([2.0]), np.zeros(1))
    r = authors_range(rec.iq[0], params)
    bin_m = params.range_of(params.fs / 256)       # 0.1874 m (c = 299792458 m/s)
    assert abs(r / bin_m - round(r / bin_m)) < 1e-9 and abs(r - 2.0) < 0.1


def test_uncalibrated_strong_clutter_is_invalid_not_wrong(params):
    rec = simulate_recording(params, Scene(snr_db=0.0), np.full(5, 1.5), np.zeros(5))
    pipe = AltitudePipeline(params)
    for f in rec.iq:
        d = pipe.process(f)
        assert not d.valid or abs(d.range - 1.5) < 0.1


def test_bad_inputs_are_user_errors(params):
    with pytest.raises(UserError):
        AltitudePipeline(params, PipelineConfig(gate=(3.0, 1.0)))
    with pytest.raises(UserError):
        AltitudePipeline(params, PipelineConfig(refine="magic"))
    with pytest.raises(UserError):
        AltitudePipeline(params).process(np.zeros((2, 16, 32), np.complex64))
    with pytest.raises(UserError):
        AltitudePipeline(params, background=np.zeros((3, 64), np.complex64))


def test_cfar_scale_exponential_closed_form():
    # one channel (k=1): pfa = (1 + alpha/N)^-N
    a = cfar_scale(1e-3, 50, 1)
    assert abs((1 + a / 50) ** -50 - 1e-3) < 1e-6


@pytest.mark.parametrize("seed", [26, 30])
def test_the_echo_of_a_floor_near_the_near_range_is_unsure_not_a_floor(params, seed):
    # without a background, a floor within a resolution cell of the near range loses part of
    # itself to the near-range fit; at 0.65 m/s its echo at 2R then explains the frame about
    # as well, and only the multipath rule kept the floor at R from winning: "uncertain"
    rng = np.random.default_rng(seed)
    r, v = float(rng.uniform(0.6, 1.1)), 0.65 * float(rng.choice([-1, 1]))
    rec = simulate_recording(params, Scene(snr_db=10.0), np.array([r]), np.array([v]),
                             seed=seed)
    unchecked = AltitudePipeline(params, PipelineConfig(half_range_check=False), "none")
    old = unchecked.process(rec.iq[0])
    assert old.valid and abs(old.range - 2 * r) < 0.15       # the failure the check is for
    new = AltitudePipeline(params, background="none").process(rec.iq[0])
    assert not new.valid and new.reason == "uncertain"
    assert abs(new.estimate - old.estimate) < 1e-9


def test_the_half_range_check_keeps_floors_far_from_the_near_range(params):
    # a floor at 1.5-4 m has nothing at half its range that the multipath rule rules out
    rng = np.random.default_rng(4)
    r, v = rng.uniform(1.5, 4.0, 30), rng.uniform(-0.8, 0.8, 30)
    rec = simulate_recording(params, Scene(snr_db=10.0), r, v, seed=4)

    def valid(check: bool) -> int:
        pipe = AltitudePipeline(params, PipelineConfig(half_range_check=check), "none")
        return sum(pipe.process(f).valid for f in rec.iq)

    assert valid(True) >= valid(False) - 1 >= 25

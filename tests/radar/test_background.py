"""The self background (radar/background.py) through the pipeline: warm-up, still hover, reset."""

from __future__ import annotations

import numpy as np
import pytest

from nbcore.errors import UserError
from radar.background import BackgroundConfig, SelfBackground
from radar.pipeline import AltitudePipeline
from radar.simulate import random_scene, simulate_recording


def _run(params, scene, h, v, seed=0, pipe=None):
    rec = simulate_recording(params, scene, h, v, seed=seed)
    pipe = pipe or AltitudePipeline(params, background="self")
    return pipe, [pipe.process(f) for f in rec.iq]


def _bob(params, n, h0, amp):
    t = np.arange(n) * params.frame_period
    w = 2 * np.pi / 7.0
    return h0 + amp * np.sin(w * t), amp * w * np.cos(w * t)


def test_warm_up_then_learning_and_readings_near_truth(params):
    h, v = _bob(params, 60, 1.6, 0.02)
    pipe, dets = _run(params, random_scene(4, snr_db=0.0), h, v)
    states = [d.background for d in dets]
    assert states[0] == "cold" and pipe.self_background.usable
    assert states[-1] in ("learning", "frozen")
    # above 0.8 m the frame alone (the joint fit) reads the floor while it warms up
    ok = np.array([d.valid for d in dets])
    err = np.array([d.range for d in dets])[ok] - h[ok]
    assert ok.mean() >= 0.9 and np.max(np.abs(err)) < 0.15


@pytest.mark.parametrize("h0", [0.5, 1.0])
def test_still_hover_holds_the_background_and_reads_no_wrong_range(params, h0):
    # bob 0.5 mm: the floor keeps its phase; what is valid must be near the floor
    h, v = _bob(params, 90, h0, 0.0005)
    _, dets = _run(params, random_scene(7, snr_db=-5.0), h, v, seed=1)
    ok = np.array([d.valid for d in dets])
    err = np.abs(np.array([d.range for d in dets]) - h)
    assert np.all(err[ok] <= 0.15)
    assert {d.reason for d in dets} <= {"ok", "uncertain", "mismatch", "warming_up",
                                        "no_detection", "outside_gate"}


def test_new_clutter_resets_the_background(params):
    h, v = _bob(params, 40, 1.5, 0.02)
    pipe, _ = _run(params, random_scene(2, snr_db=0.0), h, v)
    assert pipe.self_background.usable and pipe.self_background.resets == 0
    # the radar re-mounted: other clutter (another hardware seed, other ranges and levels)
    moved = random_scene(3, snr_db=0.0, clutter=((0.05, 0.0), (0.3, -6.0)))
    _, dets = _run(params, moved, h, v, seed=5, pipe=pipe)
    assert pipe.self_background.resets >= 1
    assert "mismatch" in {d.reason for d in dets} or "cold" in {d.background for d in dets}


def test_reset_and_bad_config(params):
    with pytest.raises(UserError):
        SelfBackground(params, BackgroundConfig(tau=0.0))
    pipe = AltitudePipeline(params, background="self")
    h, v = _bob(params, 25, 1.5, 0.02)
    _run(params, random_scene(1, snr_db=0.0), h, v, pipe=pipe)
    pipe.reset()
    assert pipe.self_background.state == "cold" and not pipe.self_background.usable


def test_random_scene_draws_within_the_documented_ranges():
    for seed in range(20):
        s = random_scene(seed)
        (r1, d1), (r2, d2) = s.clutter
        assert 0.03 <= r1 <= 0.15 and -12.0 <= d1 <= 0.0
        assert 0.15 <= r2 <= 0.35 and 6.0 <= d1 - d2 <= 18.0
        assert -6.0 <= s.floor_db <= 6.0 and s.floor_memory > 0
    assert random_scene(3) == random_scene(3) and random_scene(3) != random_scene(4)


def test_learns_the_clutter_under_a_moving_floor_and_holds_under_a_still_one(params):
    """observe() alone, on chirp-constant frames: clutter + a floor whose model is given (as
    the fit would give it). A turning floor is taken out and the clutter learned; a floor
    that keeps its phase freezes the background (it would otherwise learn the fit's error)."""
    n = params.n_samples
    rng = np.random.default_rng(3)
    clutter = (rng.standard_normal((params.n_rx, n)) + 1j * rng.standard_normal((params.n_rx, n)))
    tone = np.exp(2j * np.pi * 0.6 * np.arange(n) / n)[None, :] * np.ones((params.n_rx, 1))

    def feed(bg, phases, model_gain=1.0):
        for ph in phases:
            floor = 2.0 * np.exp(1j * ph) * tone
            iq = np.repeat((clutter + floor)[:, None, :], params.n_chirps, axis=1)
            bg.observe(iq, noise_var=1e-6, floor_model=model_gain * floor)

    bg = SelfBackground(params)
    feed(bg, 1.3 * np.arange(40))                     # the floor turns 1.3 rad a frame
    assert bg.usable and bg.state == "learning"
    assert np.abs(bg.value - clutter).max() < 1e-9    # the floor taken out, not averaged
    feed(bg, np.full(6, 0.7))                         # it stops (the last turn still learned)
    held = bg.value.copy()
    # still: a fit 10 % off would be learned as a fixed error; the background holds instead
    feed(bg, np.full(12, 0.7), model_gain=0.9)
    assert bg.state == "frozen" and np.abs(bg.value - held).max() < 1e-9


def test_difference_reading_reads_a_moving_floor_without_a_background(params):
    """No background yet (warm-up never ends here): at 0.5 m the frame alone cannot tell the
    floor from the clutter, the frame minus the one 5 frames before can (the clutter cancels),
    while the floor bobs (5 mm) and stays at one range."""
    from radar.pipeline import PipelineConfig

    h, v = _bob(params, 40, 0.5, 0.005)
    rec = simulate_recording(params, random_scene(5, snr_db=5.0), h, v, seed=2)
    out = {}
    for on in (True, False):
        cfg = PipelineConfig(difference_reading=on,
                             self_background=BackgroundConfig(warm_frames=10**6))
        pipe = AltitudePipeline(params, cfg, background="self")
        dets = [pipe.process(f) for f in rec.iq]
        out[on] = (np.array([d.valid for d in dets]), np.array([d.range for d in dets]))
    ok, r = out[True]
    assert not out[False][0].any() and not ok[:5].any() and ok.sum() >= 10
    assert np.all(np.abs(r[ok] - h[ok]) <= 0.15)

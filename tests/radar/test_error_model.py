"""The flight model's radar error table is generated from the radar `fly --sim` flies: when the
pipeline's output on the stored frames changes, regenerate it (one command)."""

from __future__ import annotations

import importlib.util
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _generator():
    spec = importlib.util.spec_from_file_location("radar_error_model",
                                                  ROOT / "bench" / "radar_error_model.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_error_model_matches_the_pipeline():
    gen = _generator()
    stored = json.loads(gen.MODEL_PATH.read_text())
    now = gen.check_outputs()
    assert now == stored["check"]["outputs"] and gen.digest(now) == stored["check"]["digest"], (
        "the radar pipeline's output on the stored frames changed: regenerate the flight "
        "model's radar error table with `.venv/bin/python bench/radar_error_model.py`")


def test_the_check_sees_the_self_backgrounds_state():
    """The stored frames are a flight processed in order: a change of the self background
    (its warm-up here) changes the outputs, and so does feeding the frames out of order."""
    from hardware.config import load_config
    from hardware.radar_input import build_pipeline
    from radar.frames import RadarParams
    from radar.pipeline import AltitudePipeline

    gen = _generator()
    stored = json.loads(gen.MODEL_PATH.read_text())["check"]["outputs"]
    base, _ = build_pipeline(load_config(None), RadarParams(), None)
    assert base.mode == "self"
    cfg = base.config
    slower = AltitudePipeline(RadarParams(), replace(
        cfg, self_background=replace(cfg.self_background, warm_frames=12)), "self")
    assert gen.check_outputs(slower) != stored
    frames = gen.load_frames()
    assert len(frames) >= 40
    fresh, _ = build_pipeline(load_config(None), RadarParams(), None)
    assert gen.outputs_on(fresh, frames[::-1])[::-1] != stored


def test_error_model_loads_and_is_sane():
    from snnir.flight import RadarErrorModel

    gen = _generator()
    obj = json.loads(gen.MODEL_PATH.read_text())
    m = RadarErrorModel.load()
    assert m.version == obj["check"]["digest"] and obj["version"] == gen.VERSION
    pv, bias, sd = m.tables([0.1, 1.0, 2.0, 3.0, 4.4])
    assert pv[0] < 0.1 and pv[-1] < 0.1 and all(pv[1:4] > 0.95)
    assert all(abs(bias[1:4]) < 0.05) and all(sd[1:4] < 0.05)
    n = len(obj["altitude"])
    assert all(len(obj[k]) == n for k in ("p_valid", "bias", "sd", "n_valid", "n_frames",
                                          "n_outliers"))
    assert all(f >= obj["source"]["min_frames"] for f in obj["n_frames"])
    assert all(0 <= o <= v <= f for o, v, f in zip(obj["n_outliers"], obj["n_valid"],
                                                    obj["n_frames"]))


def test_reader_takes_version_1_and_2_and_refuses_others(tmp_path):
    from snnir.flight import RadarErrorModel

    v1 = {"format": "neuroblimp-radar-error-model", "version": 1, "altitude": [0.0, 4.0],
          "p_valid": [0.5, 1.0], "bias": [0.0, 0.01], "sd": [0.02, 0.01], "n_valid": [1, 2],
          "check": {"digest": "abc"}}
    v2 = {**v1, "version": 2, "n_frames": [2, 2], "n_outliers": [0, 0]}
    for obj in (v1, v2):
        p = tmp_path / f"v{obj['version']}.json"
        p.write_text(json.dumps(obj))
        m = RadarErrorModel.load(p)
        assert m.version == "abc" and m.altitude == (0.0, 4.0)
        assert np.allclose(m.tables([2.0]), ([0.75], [0.005], [0.015]))
    p = tmp_path / "v3.json"
    p.write_text(json.dumps({**v2, "version": 3}))
    with pytest.raises(ValueError, match="version 3"):
        RadarErrorModel.load(p)


def test_flight_paths_are_flight_like():
    gen = _generator()
    t, h = gen.flight_path(np.random.default_rng(5), 180.0)
    assert t[0] == 0 and t[-1] == pytest.approx(180.0) and h.min() >= 0 and h.max() <= 4.5
    v = np.diff(h) / np.diff(t)
    assert np.abs(v).max() < 1.0                        # peak 0.8 m/s plus the bob
    assert gen.START[0] <= h[0] <= gen.START[1] + gen.BOB_M[1]
    # still before arming, the path from the moment it arms
    w = gen.PathWorld(t, h)
    assert w.advance_to(3.0) == h[0] and w.v == 0.0
    w.arm(3.0)
    assert w.advance_to(4.0) == pytest.approx(np.interp(1.0, t, h))

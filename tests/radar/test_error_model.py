"""The flight model's radar error table is generated from the current pipeline: when the
pipeline's output on the stored frames changes, regenerate it (one command)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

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


def test_error_model_loads_and_is_sane():
    from snnir.flight import RadarErrorModel

    m = RadarErrorModel.load()
    assert m.version == json.loads(_generator().MODEL_PATH.read_text())["check"]["digest"]
    pv, bias, sd = m.tables([0.1, 1.0, 2.0, 3.0, 4.4])
    assert pv[0] < 0.1 and pv[-1] < 0.1 and all(pv[1:4] > 0.95)
    assert all(abs(bias[1:4]) < 0.05) and all(sd[1:4] < 0.05)

"""bench/flight_jit.py (the compiled research twin of snnir.flight) equals the numpy model."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

from snnir.episode import Scenario
from snnir.episode import evaluate_population as evaluate
from snnir.flight import FlightModel, flight_references
from snnir.genome import layout, random_genomes

pytest.importorskip("numba")
ROOT = Path(__file__).resolve().parents[2]


def _jit():
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        return importlib.import_module("flight_jit")
    finally:
        sys.path.pop(0)


@pytest.mark.parametrize("model", [
    FlightModel(),
    FlightModel(h0=0.3, dropout=0.2, noise_std=0.05, randomize_pct=20),
    FlightModel(actuator=FlightModel().actuator.__class__(duty_levels=50, servo_flip_s=0.5)),
])
def test_jit_equals_numpy(model):
    jit = _jit()
    rng = np.random.default_rng(3)
    wide = (-1.6, -0.8, -0.4, -0.2, 0.0, 0.2, 0.4, 0.8, 1.6)
    g = random_genomes(layout("snn", hidden=7), 6, rng)
    refs = np.vstack([flight_references((2.5, 0.6, 3.2), 10.0), flight_references((1.0, 3.8,
                                                                                    0.3), 10.0)])
    a = evaluate(layout("snn", hidden=7, edges=wide), g, Scenario.of_flight(model, refs, 5),
                 per_episode=True)
    b = jit.evaluate("snn", g, model, refs, 5, per_episode=True, hidden=7, edges=wide)
    assert np.allclose(a, b, rtol=0, atol=1e-9)
    pid = np.column_stack([rng.uniform(0, 10, 5), rng.uniform(0, 2, 5), rng.uniform(0, 20, 5)])
    a = evaluate(layout("pid"), pid, Scenario.of_flight(model, refs, 5), per_episode=True)
    b = jit.evaluate("pid", pid, model, refs, 5, per_episode=True)
    assert np.allclose(a, b, rtol=0, atol=1e-9)
    ann = rng.uniform(-5, 5, (4, 17))
    a = evaluate(layout("ann"), ann, Scenario.of_flight(model, refs, 5), per_episode=True)
    b = jit.evaluate("ann", ann, model, refs, 5, per_episode=True)
    assert np.allclose(a, b, rtol=0, atol=1e-9)


def test_jit_records_the_trajectory():
    from snnir.flight import run_flight
    from snnir.genome import from_genome
    from snnir.reference import Batch

    jit = _jit()
    g = random_genomes(layout("snn"), 2, np.random.default_rng(1))
    refs = flight_references((2.0, 1.0), 8.0)
    a = run_flight(Batch([from_genome("snn", x) for x in g]), FlightModel(), refs, 2,
                   record=True)["h"]
    b = jit.run("snn", g, FlightModel(), refs, 2, record=True)["h"]
    assert np.allclose(a, b, rtol=0, atol=1e-9)

"""`snnir.flight` is what `fly --sim` flies: the real on-board loop (supervisor, filter, mapping,
BlimpSimulator with the actuator model, floor) fed the flight model's radar readings instead of
rendered frames gives the flight model's trajectory to 1e-9."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import snnir
from snnir.flight import (
    STREAM_RADAR_ERROR,
    STREAM_RADAR_VALID,
    FlightModel,
    RadarErrorModel,
    flight_references,
    run_flight,
)
from snnir.noise import gaussian, stream_seed, uniform
from snnir.reference import Batch

ROOT = Path(__file__).resolve().parents[2]


class _Det:
    def __init__(self, r: float, valid: bool) -> None:
        self.range, self.valid, self.reason = r, valid, "ok" if valid else "no_detection"


class TablePipeline:
    """The flight model's per-reading radar in place of the frame pipeline: the 'frame' is
    (true altitude, frame number)."""

    def __init__(self, model: FlightModel, seed: int, n_frames: int) -> None:
        self.model = model
        self.radar = model.radar_model()
        fr = np.arange(1, n_frames + 1)
        self.g = gaussian(stream_seed(seed, STREAM_RADAR_ERROR), 0, fr)
        self.u = uniform(stream_seed(seed, STREAM_RADAR_VALID), 0, fr)

    def process(self, iq: Any) -> _Det:
        h, n = float(iq[0]), int(iq[1])
        pv, bias, sd = (float(x[0]) for x in self.radar.tables(np.array([h])))
        r = h + bias + sd * float(self.g[n - 1])
        lo, hi = self.model.filter.gate
        ok = bool(self.u[n - 1] < pv) and lo <= r <= hi
        return _Det(r if ok else float("nan"), ok)


class _Frames:
    def __init__(self) -> None:
        self.n = 0

    def frame(self, r: float, v: float, rng: Any) -> np.ndarray:
        self.n += 1
        return np.array([r, self.n])


class _Log:
    def __init__(self) -> None:
        self.rows: list[tuple[Any, ...]] = []

    def row(self, *a: Any) -> None:
        self.rows.append(a)

    def event(self, *a: Any) -> None:
        pass

    def summary(self, *a: Any) -> None:
        pass

    def close(self) -> None:
        pass


def loop_flight(net: Any, waypoints: tuple[float, ...], hold: float, seed: int,
                model: FlightModel, duty_levels: int | None = None) -> dict[str, np.ndarray]:
    from hardware.clock import VirtualClock
    from hardware.config import BlimpConfig
    from hardware.loop import FlightLoop, Schedule
    from hardware.outputs import NullOutputs
    from hardware.radar_input import RadarInput
    from hardware.sim import SimOutputs, SimRadar, SimWorld
    from radar.filters import AltitudeFilter
    from snnir.reference import compile as ref_compile

    cfg = BlimpConfig().with_("pins", factory="mock").with_("motors", duty_levels=duty_levels)
    clock = VirtualClock()
    world = SimWorld(clock, h0=model.h0, actuator=cfg.actuator_config(), floor=model.floor)
    src = SimRadar(world, clock)
    src._sim = _Frames()
    schedule = Schedule(waypoints, hold)
    r = cfg.radar
    flt = AltitudeFilter(r.filter, window=r.window, keep=r.keep, min_readings=r.min_readings,
                         max_climb_rate=r.max_climb_rate, margin=r.margin,
                         stale_timeout=r.filter_stale_timeout, gate=tuple(r.gate))
    pipe = TablePipeline(model, seed, int(schedule.duration / 0.15) + 10)
    radar = RadarInput(src, pipe, flt, clock, stale_timeout=cfg.safety.stale_timeout)
    log = _Log()
    loop = FlightLoop(cfg=cfg, controller=ref_compile(net), dt=net.dt, clock=clock, radar=radar,
                      outputs=SimOutputs(NullOutputs(), world), log=log, schedule=schedule,
                      world=world, install_signals=False)
    res = loop.run()
    assert res.exit_code == 0, res.reason
    rows = np.array([(r[1], r[2], r[5]) for r in log.rows], dtype=float)
    return {"h_ref": rows[:, 0], "h": rows[:, 1], "u": rows[:, 2]}


@pytest.mark.parametrize("name", ["snn", "ann", "pid"])
def test_loop_equals_flight_model(name):
    net = snnir.load(ROOT / "examples" / f"{name}.json")
    wp, hold, seed = (2.0, 1.2, 2.6), 12.0, 3
    model = FlightModel()
    ref = loop_flight(net, wp, hold, seed, model)
    refs = flight_references(wp, hold)
    out = run_flight(Batch([net]), model, refs, seed, record=True)
    assert np.allclose(out["h"][0, 0], ref["h"], atol=1e-9, rtol=0)
    assert np.allclose(out["u"][0, 0], ref["u"], atol=1e-9, rtol=0)
    assert np.array_equal(refs[0], ref["h_ref"])
    rms = np.sqrt(np.mean((ref["h_ref"] - ref["h"]) ** 2))
    assert abs(out["rmsae"][0, 0] - rms) < 1e-9


def test_loop_equals_flight_model_through_faults():
    """Low start, the floor, a servo flip and the supervisor's modes, on an ideal radar that
    loses every frame below 0.3 m."""
    net = snnir.load(ROOT / "examples" / "pid.json")
    radar = RadarErrorModel((0.0, 0.29, 0.3, 10.0), (0.0, 0.0, 1.0, 1.0), (0, 0, 0.01, 0.01),
                            (0, 0, 0.02, 0.02))
    model = FlightModel(h0=0.4, radar=radar)
    wp, hold = (0.35, 3.0, 0.2), 8.0
    ref = loop_flight(net, wp, hold, 1, model)
    out = run_flight(Batch([net]), model, flight_references(wp, hold), 1, record=True)
    modes = set(out["mode"][0, 0].astype(int).tolist())
    assert len(modes) >= 3
    assert np.allclose(out["h"][0, 0], ref["h"], atol=1e-9, rtol=0)


def test_loop_equals_flight_model_with_quantized_pwm():
    from snnir.flight import ActuatorSpec

    net = snnir.load(ROOT / "examples" / "snn.json")
    model = FlightModel(actuator=ActuatorSpec(duty_levels=40))
    wp, hold = (2.2, 0.9), 10.0
    ref = loop_flight(net, wp, hold, 2, model, duty_levels=40)
    out = run_flight(Batch([net]), model, flight_references(wp, hold), 2, record=True)
    assert np.allclose(out["h"][0, 0], ref["h"], atol=1e-9, rtol=0)

"""The loop on mock pins (gpiozero MockFactory, MockPWMPin): pin states, exceptions, landing,
and the Position2Go adapter against the radar issue's fake device on a pseudo-terminal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import snnir
from hardware.clock import MonotonicClock, VirtualClock
from hardware.command import Command
from hardware.config import load_config
from hardware.flightlog import FlightLog, read_flight_log
from hardware.loop import EXIT_INTERNAL, EXIT_OK, FlightLoop, Schedule
from hardware.outputs import GpioOutputs, make_pin_factory
from hardware.radar_input import RadarInput, build_pipeline
from hardware.sim import SimOutputs, SimRadar, SimWorld
from snnir.reference import compile as ref_compile

ROOT = Path(__file__).resolve().parents[2]
CFG = load_config(None).with_("pins", factory="mock")


class PinProbe:
    """Outputs wrapper that snapshots the mock pins after every command."""

    def __init__(self, inner):
        self.inner, self.states = inner, []

    def apply(self, cmd):
        self.inner.apply(cmd)
        self.states.append((cmd, self.inner.pin_states()))

    def off(self):
        self.inner.off()
        self.states.append((None, self.inner.pin_states()))

    def close(self):
        self.inner.close()


def _sim_loop(tmp, controller, *, duration=20.0, waypoints=(1.5,), port=None, cfg=CFG):
    clock = VirtualClock()
    pins = GpioOutputs(cfg, make_pin_factory("mock"))
    world = SimWorld(clock, h0=1.0, actuator=cfg.actuator_config())
    src = SimRadar(world, clock)
    pipe, flt = build_pipeline(cfg, src.params, src.background())
    probe = PinProbe(pins)
    log = FlightLog(tmp / "f.csv")
    loop = FlightLoop(cfg=cfg, controller=controller, dt=0.2, clock=clock,
                      radar=RadarInput(src, pipe, flt, clock), outputs=SimOutputs(probe, world),
                      log=log, schedule=Schedule(waypoints, duration), duration=duration,
                      world=world, port=port, install_signals=False)
    return loop, probe, pins


def _expect_pins(cmd, st):
    if cmd is None:                               # off(): motors zero, servo neutral
        assert st["motor1_pwm"] == 0 and st["motor2_pwm"] == 0
        assert st["servo"] == pytest.approx(1500e-6 / 0.02)
        return
    assert st["motor1_pwm"] == pytest.approx(cmd.duty[0])
    assert st["motor2_pwm"] == pytest.approx(cmd.duty[1])
    assert st["servo"] == pytest.approx(cmd.pulse_us * 1e-6 / 0.02)
    assert st["motor1_dir"] == 0 and st["motor2_dir"] == 0


def test_pins_follow_the_mapping_and_end_off(tmp):
    net = snnir.load(ROOT / "examples" / "snn.json")
    loop, probe, pins = _sim_loop(tmp, ref_compile(net))
    res = loop.run()
    assert res.exit_code == EXIT_OK
    cmds = [c for c, _ in probe.states if c is not None]
    assert len(cmds) == 100
    for cmd, st in probe.states:
        _expect_pins(cmd, st)
    assert any(c.duty[0] > 0 for c in cmds)
    assert {c.pulse_us for c in cmds} <= {500.0, 2500.0}
    assert probe.states[-1][0] is None            # the last thing: off()
    assert pins.factory.pin(17).frequency == pytest.approx(50.0)
    assert pins.factory.pin(19).frequency == pytest.approx(20000.0)


class Exploding:
    def __init__(self, inner, after):
        self.inner, self.after, self.n = inner, after, 0

    def reset(self):
        self.inner.reset()

    def step(self, e):
        self.n += 1
        if self.n > self.after:
            raise RuntimeError("kernel fault (injected)")
        return self.inner.step(e)


def test_exception_motors_off_servo_neutral_exit_70(tmp, capsys):
    net = snnir.load(ROOT / "examples" / "snn.json")
    loop, probe, _ = _sim_loop(tmp, Exploding(ref_compile(net), 30))
    res = loop.run()
    assert res.exit_code == EXIT_INTERNAL
    assert "kernel fault (injected)" in capsys.readouterr().err
    assert any(c is not None and c.duty[0] > 0 for c, _ in probe.states)
    cmd, st = probe.states[-1]
    _expect_pins(None, st)
    d = read_flight_log(tmp / "f.csv")
    assert d["summary"]["exit_code"] == 70 and "RuntimeError" in d["summary"]["reason"]
    assert len(d["t"]) == res.ticks


class ScriptedPort:
    """A command port that issues commands at given loop times."""

    def __init__(self, loop_ref, script):
        self.loop_ref, self.script, self.replies = loop_ref, list(script), []

    def poll(self, handle):
        loop = self.loop_ref[0]
        while self.script and loop.t >= self.script[0][0]:
            _, cmd = self.script.pop(0)
            self.replies.append(handle(cmd))

    def close(self):
        pass


def test_land_ramps_down_then_motors_off(tmp):
    net = snnir.load(ROOT / "examples" / "ann.json")
    ref = [None]
    port = ScriptedPort(ref, [(10.0, Command("land"))])
    loop, probe, _ = _sim_loop(tmp, ref_compile(net), duration=120.0, waypoints=(1.5,),
                               port=port)
    ref[0] = loop
    res = loop.run()
    assert port.replies == ["ok land"]
    assert res.exit_code == EXIT_OK and res.reason.startswith("landed")
    d = read_flight_log(tmp / "f.csv")
    after = d["t"] > 10.2
    href = d["h_ref"][after]
    assert np.all(np.diff(href) <= 1e-9) and href[-1] == pytest.approx(0.3)
    assert np.max(-np.diff(href)) <= 0.1 * 0.2 + 1e-6       # land_rate 0.1 m/s
    assert d["t"][-1] < 100
    _expect_pins(None, probe.states[-1][1])


class _SteadyController:
    """A controller that cannot settle low: a constant 0.2 V, whatever the error."""

    latency = 0

    def reset(self) -> None:
        pass

    def step(self, error: float) -> float:
        return 0.2

    def counters(self) -> dict:
        return {"steps": 0}


def test_land_times_out_with_motors_off_when_the_blimp_cannot_get_down(tmp):
    ref = [None]
    port = ScriptedPort(ref, [(10.0, Command("land"))])
    loop, probe, _ = _sim_loop(tmp, _SteadyController(), duration=200.0, waypoints=(1.5,),
                               port=port)
    ref[0] = loop
    res = loop.run()
    assert res.exit_code == EXIT_OK and res.reason.startswith("landed (timeout")
    d = read_flight_log(tmp / "f.csv")
    # ramp from about 1 m to 0.3 m at 0.1 m/s (< 15 s), then the 20 s timeout
    assert 10.0 + 20.0 < d["t"][-1] < 10.0 + 15.0 + 20.0 + 1.0
    _expect_pins(None, probe.states[-1][1])


class DescentProbe(PinProbe):
    """A PinProbe that hangs the fake device after the loop's 8th tick with a fresh altitude
    (not at a fixed frame: a loaded machine can start the loop seconds after the device),
    and ends the flight 3 ticks after the supervisor entered descent."""

    loop: FlightLoop | None = None
    fake = None
    fresh_ticks = 0
    descent_ticks = 0

    def apply(self, cmd):
        super().apply(cmd)
        if self.loop is None:
            return
        if self.loop.altitude is not None:
            self.fresh_ticks += 1
            if self.fresh_ticks == 8:
                n = self.fake._n
                self.fake.faults.update({k: "silence" for k in range(n, n + 3)})
        if self.loop.supervisor.mode == "descent":
            self.descent_ticks += 1
            if self.descent_ticks >= 3:
                self.loop.duration = 0.0         # the next tick ends it: "duration reached"


def test_fake_position2go_pins_and_radar_silence(tmp):
    """The real adapter (radar.device) over a pty to the fake device; a hang = stale radar."""
    from radar.device import Position2Go
    from radar.fake import FakePosition2Go
    from radar.frames import RadarParams
    from radar.simulate import FrameSimulator, Scene

    params = RadarParams()
    scene = Scene(snr_db=10.0, clutter=(), dc_codes=0.0)
    sim = FrameSimulator(params, scene)
    rng = np.random.default_rng(1)
    cfg = CFG.with_("safety", zero_s=0.4)

    def frames(n):
        return sim.frame(1.2, 0.0, rng)

    net = snnir.pid(0.8, 0.0, 0.5)              # gentle: pushes up towards 2 m
    with FakePosition2Go(frames) as fake:
        dev = Position2Go(fake.port)
        dev.start(cfg.radar.frame_period)
        clock = MonotonicClock()
        pipe, flt = build_pipeline(cfg, dev.params)
        pins = GpioOutputs(cfg, make_pin_factory("mock"))
        probe = DescentProbe(pins)
        # the flight ends (as `--duration` does) 3 ticks into the descent, however late a
        # loaded machine let the fake device send its frames; 15 s is only the bound
        loop = FlightLoop(cfg=cfg, controller=ref_compile(net), dt=0.2, clock=clock,
                          radar=RadarInput(dev, pipe, flt, clock), outputs=probe,
                          log=FlightLog(tmp / "f.csv"), schedule=Schedule((2.0,), 15.0),
                          duration=15.0, install_signals=False)
        probe.loop, probe.fake = loop, fake
        res = loop.run()
    assert res.exit_code == EXIT_OK
    d = read_flight_log(tmp / "f.csv")
    ok = d["valid"] > 0
    assert ok.sum() >= 5
    assert np.all(np.abs(d["altitude"][ok] - 1.2) < 0.15)
    flying = [(c, st) for c, st in probe.states if c is not None and c.duty[0] > 0]
    assert flying, "never drove the motors"
    for cmd, st in probe.states:
        _expect_pins(cmd, st)
    # frames stop: stale 0.5 s later -> zero -> descent at -0.35 V (servo 180)
    ev = [text for _, text in d["events"]]
    assert any("fly -> zero" in e for e in ev) and any("zero -> descent" in e for e in ev)
    last_cmd = [c for c, _ in probe.states if c is not None][-1]
    assert last_cmd.u == pytest.approx(-0.35) and last_cmd.servo_deg == 180.0
    _expect_pins(None, probe.states[-1][1])


def test_mock_pins_keep_a_bounded_history() -> None:
    """gpiozero's MockPin keeps every state change; over a 24 h `fly --sim` that was the loop's
    only memory growth. The factory `fly --sim` uses keeps the last few."""
    from hardware.outputs import MOCK_PIN_HISTORY, make_pin_factory

    factory = make_pin_factory("mock")
    pin = factory.pin(19)
    pin.function = "output"
    pin.frequency = 100
    for k in range(10 * MOCK_PIN_HISTORY):
        pin.state = (k % 7) / 7
    assert len(pin.states) <= 2 * MOCK_PIN_HISTORY
    assert pin.states[-1].state == pytest.approx(((10 * MOCK_PIN_HISTORY - 1) % 7) / 7)
    factory.close()

"""The u -> (servo, duty) mapping and the simulator's actuator model."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blimp.actuator import (
    ActuatorConfig,
    ActuatorMapping,
    ActuatorModel,
    duty_of_speed,
    servo_pulse_us,
    speed_of_duty,
)
from nbcore.errors import UserError


def test_duty_formula_and_dead_zone() -> None:
    assert duty_of_speed(1.0) == pytest.approx(10.0 / 45)
    assert duty_of_speed(10.0) == pytest.approx((6.375 + 36.25) / 45)
    assert duty_of_speed(12.0) == duty_of_speed(10.0)
    assert duty_of_speed(0.89) == 0.0 and duty_of_speed(0.0) == 0.0
    assert duty_of_speed(0.9) > 0
    assert speed_of_duty(duty_of_speed(4.2)) == pytest.approx(4.2)
    q = ActuatorConfig(duty_levels=100)
    assert duty_of_speed(4.2, q) * 100 == pytest.approx(round(duty_of_speed(4.2) * 100))


def test_mapping_directions_and_saturation() -> None:
    act = ActuatorMapping()
    up = act.command(5.0)
    assert up.u == 3.3 and up.servo_deg == 0.0 and up.direction == 1
    assert up.duty[0] == up.duty[1] == pytest.approx(duty_of_speed(10.0))
    assert up.pulse_us == 500.0
    down = act.command(-1.0)
    assert down.servo_deg == 180.0 and down.direction == -1 and down.pulse_us == 2500.0
    assert down.duty[0] == pytest.approx(duty_of_speed(1.0 * 10 / 3.3))
    assert servo_pulse_us(90.0) == 1500.0
    with pytest.raises(ValueError):
        act.command(float("nan"))


def test_hysteresis_holds_the_servo_near_zero() -> None:
    act = ActuatorMapping()                     # up, band 0.3 V
    for u in (0.2, -0.2, 0.0, -0.29, 0.1):
        cmd = act.command(u)
        assert cmd.servo_deg == 0.0
    # an opposite-sign u inside the band gets no thrust (propellers point up)
    assert act.command(-0.25).duty == (0.0, 0.0)
    assert act.command(-0.31).servo_deg == 180.0
    assert act.command(0.29).servo_deg == 180.0
    assert act.command(0.31).servo_deg == 0.0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=1, max_size=50), st.floats(0.0, 1.0))
def test_servo_flips_only_outside_the_band(us: list[float], band: float) -> None:
    act = ActuatorMapping(ActuatorConfig(hysteresis=band))
    side = 1
    for u in us:
        cmd = act.command(u)
        if cmd.direction != side:
            assert abs(u) > band and math.copysign(1, u) == cmd.direction
        side = cmd.direction
        assert 0.0 <= cmd.duty[0] <= 1.0 and cmd.duty[0] == cmd.duty[1]
        assert cmd.duty[0] == 0.0 or cmd.speed >= 0.9


def test_model_with_everything_off_is_saturation() -> None:
    cfg = ActuatorConfig(dead_zone=0.0, hysteresis=0.0, servo_flip_s=0.0)
    m = ActuatorModel(cfg)
    for u in (1.0, -2.0, 0.5, 4.0, -4.0, 0.0):
        assert m.step(u, 0.2) == pytest.approx(max(-3.3, min(3.3, u)), abs=1e-12)


def test_model_dead_zone_and_servo_travel() -> None:
    m = ActuatorModel()
    assert m.step(0.2, 0.2) == 0.0                     # 0.6 speed units: no thrust
    assert m.step(1.0, 0.2) == pytest.approx(1.0)
    # a flip takes 0.3 s: over the first 0.2 s the thrust passes through horizontal
    first = m.step(-1.0, 0.2)
    assert -1.0 < first < 0.0 + 0.6
    second = m.step(-1.0, 0.2)
    assert -1.0 <= second < first
    assert m.step(-1.0, 0.2) == pytest.approx(-1.0)
    assert m.angle == 180.0


def test_config_validation() -> None:
    with pytest.raises(UserError):
        ActuatorConfig(hysteresis=-1)
    with pytest.raises(UserError):
        ActuatorConfig(duty_levels=0)


def test_module_example() -> None:
    import doctest

    import blimp.actuator

    assert doctest.testmod(blimp.actuator).failed == 0

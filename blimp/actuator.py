"""From motor command u [V] to the hardware: servo angle and the duty of both motors.

The one mapping that the simulator and the on-board runtime share:

    >>> from blimp.actuator import ActuatorMapping
    >>> act = ActuatorMapping()          # starts pointing up (servo at 0 degrees)
    >>> cmd = act.command(1.5)           # every control tick
    >>> cmd.servo_deg, round(cmd.duty[0], 4), cmd.servo_pulse_us
    (0.0, 0.5078, 500.0)

Rules (docs/REFERENCES.md, authors' hardware):
- u is saturated to +-u_max (3.3 V); speed s = 10 |u| / 3.3 (our assumption).
- u > 0 thrusts up with the shaft at 0 degrees, u < 0 down with the shaft at 180 degrees.
  The servo changes side only when u leaves the band [-hysteresis, +hysteresis]; inside the
  band it keeps its side, so noise around u = 0 does not make it chatter. A u inside the band
  of the sign opposite to the servo's side gets no thrust (the propellers point the wrong way).
  The default band, 0.3 V, is about the dead zone (speed 0.9 = 0.297 V), so the band costs no
  thrust the motors could have given.
- speed < 0.9 gives no thrust: duty 0. Otherwise duty = (6.375 + 3.625 s) / 45, both motors
  alike, optionally quantized to `duty_levels` steps (the PWM's resolution).
- Servo pulse 500-2500 us over 0-180 degrees at 50 Hz.

`ActuatorModel` adds what the simulator needs on top: the servo's travel time (about 0.3 s
per 180 degrees) during which the thrust's vertical part is |thrust| cos(angle), and the
effective u that reaches the plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The authors' duty formula: duty = (DUTY_OFFSET + DUTY_SLOPE * s) / DUTY_SCALE.
DUTY_OFFSET = 6.375
DUTY_SLOPE = 3.625
DUTY_SCALE = 45.0


@dataclass(frozen=True)
class ActuatorConfig:
    """Motor, driver and servo constants. Setting a feature to 0 (or None) turns it off."""

    u_max: float = 3.3             # full-scale command [V]
    speed_max: float = 10.0        # full speed in the authors' units (s = speed_max u / u_max)
    dead_zone: float = 0.9         # speeds below this give no thrust [speed units]
    hysteresis: float = 0.3        # servo switching band around u = 0 [V]
    duty_levels: int | None = None  # PWM resolution (e.g. 100 or 255); None: continuous
    servo_flip_s: float = 0.3      # servo travel time for 180 degrees [s]; 0: instantaneous
    up_deg: float = 0.0            # servo angle that thrusts up
    down_deg: float = 180.0        # servo angle that thrusts down
    servo_min_us: float = 500.0    # pulse width at 0 degrees
    servo_max_us: float = 2500.0   # pulse width at 180 degrees

    def __post_init__(self) -> None:
        from nbcore.errors import UserError

        for name in ("u_max", "speed_max"):
            if not getattr(self, name) > 0:
                raise UserError(f"actuator {name} must be > 0, got {getattr(self, name)}")
        for name in ("dead_zone", "hysteresis", "servo_flip_s"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise UserError(f"actuator {name} must be >= 0, got {v}")
        if self.duty_levels is not None and self.duty_levels < 1:
            raise UserError(f"actuator duty_levels must be >= 1, got {self.duty_levels}")


@dataclass(frozen=True)
class ActuatorCommand:
    """What the hardware gets for one control tick."""

    servo_deg: float               # target shaft angle: up_deg or down_deg
    duty: tuple[float, float]      # PWM duty of motor 1 and motor 2, in [0, 1]
    speed: float                   # commanded speed magnitude (0 in the dead zone)
    direction: int                 # +1: servo on the up side, -1: down side
    u: float                       # the saturated command this came from [V]
    pulse_us: float                # servo pulse width for servo_deg

    @property
    def servo_pulse_us(self) -> float:
        return self.pulse_us


def duty_of_speed(speed: float, cfg: ActuatorConfig = ActuatorConfig()) -> float:
    """Duty for a speed magnitude: 0 below the dead zone, else the authors' formula
    (speed clipped to speed_max), quantized to cfg.duty_levels."""
    if speed <= 0.0 or speed < cfg.dead_zone:
        return 0.0
    duty = (DUTY_OFFSET + DUTY_SLOPE * min(speed, cfg.speed_max)) / DUTY_SCALE
    if cfg.duty_levels:
        duty = round(duty * cfg.duty_levels) / cfg.duty_levels
    return min(max(duty, 0.0), 1.0)


def speed_of_duty(duty: float, cfg: ActuatorConfig = ActuatorConfig()) -> float:
    """The speed a duty produces (the formula's inverse); 0 for duty 0 or below the dead zone."""
    if duty <= 0.0:
        return 0.0
    s = (DUTY_SCALE * duty - DUTY_OFFSET) / DUTY_SLOPE
    return 0.0 if s < cfg.dead_zone or s <= 0 else min(s, cfg.speed_max)


def servo_pulse_us(angle_deg: float, cfg: ActuatorConfig = ActuatorConfig()) -> float:
    """Pulse width [us] for a shaft angle in [0, 180] degrees (clipped)."""
    a = min(max(angle_deg, 0.0), 180.0)
    return cfg.servo_min_us + (cfg.servo_max_us - cfg.servo_min_us) * a / 180.0


class ActuatorMapping:
    """u [V] -> `ActuatorCommand`, with the servo's hysteresis as its only state.

    Used as is by the on-board runtime (call `command(u)` once per control tick, `reset()`
    before a flight) and by `ActuatorModel` in the simulator."""

    def __init__(self, config: ActuatorConfig | None = None, direction: int = 1) -> None:
        self.config = config or ActuatorConfig()
        self.reset(direction)

    def reset(self, direction: int = 1) -> None:
        """Servo side before the first command: +1 up (default: a blimp starts low), -1 down."""
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction!r}")
        self.direction = direction

    def command(self, u: float) -> ActuatorCommand:
        cfg = self.config
        u = float(u)
        if not math.isfinite(u):
            raise ValueError(f"motor command must be finite, got {u!r}")
        u = min(max(u, -cfg.u_max), cfg.u_max)
        # Switch sides only outside the band (strictly, so that hysteresis 0 still switches
        # on any nonzero u and keeps the side at u = 0).
        if u > cfg.hysteresis:
            self.direction = 1
        elif u < -cfg.hysteresis:
            self.direction = -1
        aligned = u * self.direction > 0
        speed = abs(u) * cfg.speed_max / cfg.u_max if aligned else 0.0
        duty = duty_of_speed(speed, cfg)
        if duty == 0.0:
            speed = 0.0
        angle = cfg.up_deg if self.direction > 0 else cfg.down_deg
        return ActuatorCommand(angle, (duty, duty), speed, self.direction, u,
                               servo_pulse_us(angle, cfg))

    __call__ = command


class ActuatorModel:
    """The actuator in the simulator: the mapping, then the physics that reaches the plant.

    `step(u, dt)` returns the mean effective command [V] over the next dt seconds with u held:
    the thrust the motors' duty produces (dead zone and duty quantization included), times
    cos(shaft angle) while the servo travels at 180 degrees per `servo_flip_s`."""

    #: substep for the servo's travel [s]
    SUBSTEP = 0.01

    def __init__(self, config: ActuatorConfig | None = None) -> None:
        self.mapping = ActuatorMapping(config)
        self.config = self.mapping.config
        self.reset()

    def reset(self, direction: int = 1) -> None:
        self.mapping.reset(direction)
        cfg = self.config
        self.angle = cfg.up_deg if direction > 0 else cfg.down_deg
        self.last: ActuatorCommand | None = None

    def thrust_speed(self, cmd: ActuatorCommand) -> float:
        """The speed the motors really turn at: from the (quantized) duty when the PWM is
        quantized, else the commanded speed itself (no round trip through the formula)."""
        if cmd.duty[0] == 0.0:
            return 0.0
        return speed_of_duty(cmd.duty[0], self.config) if self.config.duty_levels else cmd.speed

    def step(self, u: float, dt: float) -> float:
        cfg = self.config
        cmd = self.mapping.command(u)
        self.last = cmd
        volts = self.thrust_speed(cmd) * cfg.u_max / cfg.speed_max
        target = cmd.servo_deg
        if cfg.servo_flip_s == 0.0 or self.angle == target:
            self.angle = target
            return volts * _vertical(target, cfg)
        rate = abs(cfg.down_deg - cfg.up_deg) / cfg.servo_flip_s      # degrees per second
        n = max(1, math.ceil(dt / self.SUBSTEP - 1e-9))
        h = dt / n
        acc = 0.0
        for _ in range(n):
            # the mean of cos over a substep, by its midpoint
            a0 = self.angle
            self.angle = _toward(a0, target, rate * h)
            acc += _vertical(0.5 * (a0 + self.angle), cfg)
        return volts * acc / n


def _toward(a: float, target: float, step: float) -> float:
    return target if abs(target - a) <= step else a + math.copysign(step, target - a)


def _vertical(angle: float, cfg: ActuatorConfig) -> float:
    """Vertical part of the thrust at a shaft angle: +1 at up_deg, -1 at down_deg."""
    span = cfg.down_deg - cfg.up_deg
    if span == 0:
        return 1.0
    x = (angle - cfg.up_deg) / span        # 0 up .. 1 down
    if x <= 0.0:
        return 1.0
    if x >= 1.0:
        return -1.0
    return math.cos(math.pi * x)

"""`blimp.toml`: pins, limits, calibration and safety settings of one blimp.

Every key is optional; a missing key takes the default below (the authors' wiring,
docs/REFERENCES.md#authors-repository).
Unknown sections or keys are errors (a typo must not silently fall back to a default), and
each error names the file and the key. FORMATS.md ("Flight log") lists every key.

Imports only the standard library (plus tomli on Python < 3.11), so the loop stays light.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from nbcore.errors import UserError

#: GPIOs with a hardware PWM channel on the BCM2835 (PWM0: 12, 18; PWM1: 13, 19).
HARDWARE_PWM_PINS = {12: 0, 13: 1, 18: 0, 19: 1}
PIN_FACTORIES = ("pigpio", "lgpio", "rpigpio", "native", "mock")


@dataclass(frozen=True)
class PinsConfig:
    factory: str = "pigpio"          # gpiozero pin factory on the Pi; "mock" for tests / --sim
    motor1_pwm: int = 19
    motor1_dir: int = 26
    motor2_pwm: int = 12
    motor2_dir: int = 21
    servo: int = 17


@dataclass(frozen=True)
class MotorsConfig:
    pwm_frequency: float = 20000.0   # Hz; DRV8835 takes up to 250 kHz (REFERENCES.md#drv8835)
    hardware_pwm: bool = True        # pigpio hardware PWM where the pin has a channel
    motor1_reverse: bool = False     # level of the DIR (PHASE) pin: False = low
    motor2_reverse: bool = False
    max_duty: float = 1.0            # a hard ceiling on the duty, after the mapping
    dead_zone: float = 0.9           # speed units (blimp.actuator)
    hysteresis: float = 0.3          # V, servo switching band
    u_max: float = 3.3               # V
    duty_levels: int | None = None   # PWM resolution of the duty formula; None: continuous


@dataclass(frozen=True)
class ServoConfig:
    min_us: float = 500.0            # pulse at 0 degrees
    max_us: float = 2500.0           # pulse at 180 degrees
    frequency: float = 50.0          # Hz
    up_deg: float = 0.0              # shaft angle that thrusts up
    down_deg: float = 180.0          # shaft angle that thrusts down
    neutral_deg: float = 90.0        # where the servo goes when the loop stops (horizontal)


@dataclass(frozen=True)
class RadarConfig:
    port: str = "auto"               # "auto": /dev/serial/by-id/*IFX_CDC*
    calibration: str | None = None   # background .npz (neuroblimp radar calibrate)
    background: str = "self"         # without a calibration: self (learned in flight) | none
    refine: str = "fit"
    pfa: float = 1e-3
    gate: tuple[float, float] = (0.2, 4.0)
    # A median of 3 readings (0.45 s): the pipeline's per-frame error is ~2 cm, so the filter
    # only has to reject outliers. The authors' 15-reading window (filter="authors", window=15,
    # keep=9) lags ~1 s, which destabilizes controllers evolved without delay: measured in
    # `fly --sim` with the demo's controllers, PID RMSAE 1.72 m with it, 0.31 m with this.
    filter: str = "median"           # median, authors (sorted window, mean of the middle), none
    window: int = 3                  # readings in the filter's window (authors: 15)
    keep: int = 3                    # middle readings averaged (authors: 9)
    min_readings: int = 3            # readings before the first estimate
    max_climb_rate: float = 1.0      # m/s, filter plausibility gate
    margin: float = 0.15             # m, filter plausibility margin
    filter_stale_timeout: float = 1.0  # s: the filter empties its window (safety acts sooner)
    frame_period: float = 0.150      # s, automatic trigger period


@dataclass(frozen=True)
class SafetyConfig:
    stale_timeout: float = 0.5       # s without a valid altitude before motors go to zero
    zero_s: float = 1.0              # s of zero thrust before the slow descent
    descent_u: float = -0.35         # V during the slow descent (just past the dead zone)
    descent_s: float = 20.0          # s of slow descent; then motors stay off
    resume_valid: int = 3            # consecutive valid ticks before the controller resumes
    envelope: tuple[float, float] = (0.0, 4.0)   # m, safe altitude envelope
    envelope_u: float = 0.5          # V, the bounded command back into the envelope
    land_rate: float = 0.1           # m/s, set-point ramp of `land`
    land_altitude: float = 0.3       # m, where `land` ends
    land_hold_s: float = 2.0         # s at land_altitude before the motors go off
    land_timeout_s: float = 20.0     # s after the ramp ends: motors off even if not down


@dataclass(frozen=True)
class WatchdogConfig:
    enabled: bool = True
    # s without a heartbeat before the watchdog trips; unset: derived from the loop period
    # (0.45 s at 5 Hz: hardware.watchdog.timeout_for)
    timeout: float | None = None
    start_timeout: float = 20.0      # s for the watchdog process to start (slow on a Pi Zero)


@dataclass(frozen=True)
class LoopConfig:
    deadline_slack: float = 0.02     # s: a tick applied later than its deadline + this misses
    command_port: int = 8765         # 127.0.0.1 TCP; 0: any free port; -1: off
    fsync_interval: float = 1.0      # s of wall time between fsyncs of the flight log
    # scheduling of the loop on real-time clocks, where permitted (hardware/realtime.py)
    nice: int = -10
    rt_priority: int = 10            # SCHED_RR priority; 0: no real-time policy


@dataclass(frozen=True)
class BlimpConfig:
    pins: PinsConfig = field(default_factory=PinsConfig)
    motors: MotorsConfig = field(default_factory=MotorsConfig)
    servo: ServoConfig = field(default_factory=ServoConfig)
    radar: RadarConfig = field(default_factory=RadarConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    source: str = "<defaults>"

    def actuator_config(self) -> Any:
        """The `blimp.actuator.ActuatorConfig` of these settings (the shared u mapping)."""
        from blimp.actuator import ActuatorConfig

        m, s = self.motors, self.servo
        return ActuatorConfig(u_max=m.u_max, dead_zone=m.dead_zone, hysteresis=m.hysteresis,
                              duty_levels=m.duty_levels, up_deg=s.up_deg, down_deg=s.down_deg,
                              servo_min_us=s.min_us, servo_max_us=s.max_us)

    def with_(self, section: str, **changes: Any) -> BlimpConfig:
        """A copy with some keys of one section changed (validated again)."""
        cfg = replace(self, **{section: replace(getattr(self, section), **changes)})
        validate(cfg)
        return cfg


_CLASSES = {"pins": PinsConfig, "motors": MotorsConfig, "servo": ServoConfig,
            "radar": RadarConfig, "safety": SafetyConfig, "watchdog": WatchdogConfig,
            "loop": LoopConfig}


_INT_KEYS = {"radar.window", "radar.keep", "radar.min_readings", "safety.resume_valid",
             "loop.command_port", "loop.nice", "loop.rt_priority"}


def _toml() -> Any:
    if sys.version_info >= (3, 11):
        import tomllib
        return tomllib
    import tomli  # core dependency on Python < 3.11
    return tomli


def load_config(path: str | os.PathLike[str] | None) -> BlimpConfig:
    """The settings of `path` (blimp.toml), or the defaults when `path` is None."""
    if path is None:
        cfg = BlimpConfig()
        validate(cfg)
        return cfg
    from nbcore.fileio import read_text

    p = Path(path)
    text = read_text(p, "config ")
    try:
        data = _toml().loads(text)
    except ValueError as exc:   # TOMLDecodeError is a ValueError
        raise UserError(f"not valid TOML: {exc}", where=str(p)) from None
    return config_from_dict(data, source=str(p))


def config_from_dict(data: dict[str, Any], *, source: str = "<dict>") -> BlimpConfig:
    sections: dict[str, Any] = {}
    for name, table in data.items():
        if name not in _CLASSES:
            raise UserError(f"unknown section [{name}] (sections: {', '.join(_CLASSES)})",
                            where=source)
        if not isinstance(table, dict):
            raise UserError(f"[{name}] must be a table", where=source)
        cls = _CLASSES[name]
        defaults = cls()
        kwargs = {}
        known = {f.name: f for f in fields(cls)}
        for key, value in table.items():
            if key not in known:
                raise UserError(f"unknown key {name}.{key} (keys: {', '.join(known)})",
                                where=source)
            kwargs[key] = _coerce(value, getattr(defaults, key), f"{name}.{key}", source)
        sections[name] = cls(**kwargs)
    cfg = BlimpConfig(**sections, source=source)
    validate(cfg)
    return cfg


def _coerce(value: Any, default: Any, key: str, source: str) -> Any:
    where = f"{source}: {key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise UserError(f"must be true or false, got {value!r}", where=where)
        return value
    if isinstance(default, tuple):
        if not (isinstance(value, list) and len(value) == len(default) and
                all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise UserError(f"must be a list of {len(default)} numbers, got {value!r}",
                            where=where)
        return tuple(float(v) for v in value)
    if isinstance(default, int) and (key.startswith("pins.") or key in _INT_KEYS):
        if not isinstance(value, int) or isinstance(value, bool):
            raise UserError(f"must be an integer, got {value!r}", where=where)
        return value
    if isinstance(default, (int, float)) or default is None:
        if key == "motors.duty_levels":
            if value is None or value is False or value == 0:
                return None
            if not isinstance(value, int) or isinstance(value, bool):
                raise UserError(f"must be an integer, got {value!r}", where=where)
            return value
        if key == "radar.calibration":
            if not isinstance(value, str):
                raise UserError(f"must be a path string, got {value!r}", where=where)
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(f"must be a number, got {value!r}", where=where)
        if not math.isfinite(value):
            raise UserError(f"must be finite, got {value!r}", where=where)
        return type(default)(value) if isinstance(default, int) else float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise UserError(f"must be a string, got {value!r}", where=where)
        return value
    return value


def validate(cfg: BlimpConfig) -> None:
    """Range checks across keys; a `UserError` naming the key."""
    src = cfg.source

    def bad(key: str, msg: str) -> UserError:
        return UserError(msg, where=f"{src}: {key}")

    p = cfg.pins
    if p.factory not in PIN_FACTORIES:
        raise bad("pins.factory", f"unknown pin factory {p.factory!r} "
                  f"(choose from {', '.join(PIN_FACTORIES)})")
    pins = {"motor1_pwm": p.motor1_pwm, "motor1_dir": p.motor1_dir,
            "motor2_pwm": p.motor2_pwm, "motor2_dir": p.motor2_dir, "servo": p.servo}
    for k, v in pins.items():
        if not 0 <= v <= 27:
            raise bad(f"pins.{k}", f"GPIO must be 0..27, got {v}")
    if len(set(pins.values())) != len(pins):
        raise bad("pins", f"two outputs share a GPIO: {pins}")
    m = cfg.motors
    if not 0 < m.pwm_frequency <= 1e6:
        raise bad("motors.pwm_frequency", f"must be in (0, 1e6] Hz, got {m.pwm_frequency}")
    if not 0 < m.max_duty <= 1:
        raise bad("motors.max_duty", f"must be in (0, 1], got {m.max_duty}")
    if m.duty_levels is not None and m.duty_levels < 1:
        raise bad("motors.duty_levels", f"must be >= 1, got {m.duty_levels}")
    for k in ("dead_zone", "hysteresis"):
        if getattr(m, k) < 0:
            raise bad(f"motors.{k}", f"must be >= 0, got {getattr(m, k)}")
    if not m.u_max > 0:
        raise bad("motors.u_max", f"must be > 0, got {m.u_max}")
    s = cfg.servo
    if not 0 < s.min_us < s.max_us < 1e6 / s.frequency:
        raise bad("servo.min_us", f"need 0 < min_us < max_us < the frame ({1e6 / s.frequency:g}"
                  f" us), got {s.min_us}..{s.max_us}")
    for k in ("up_deg", "down_deg", "neutral_deg"):
        if not 0 <= getattr(s, k) <= 180:
            raise bad(f"servo.{k}", f"must be 0..180 degrees, got {getattr(s, k)}")
    r = cfg.radar
    if not 0 <= r.gate[0] < r.gate[1]:
        raise bad("radar.gate", f"need 0 <= min < max, got {list(r.gate)}")
    if r.filter not in ("authors", "median", "none"):
        raise bad("radar.filter", f"unknown filter {r.filter!r} (authors, median, none)")
    if not 1 <= r.keep <= r.window or not 1 <= r.min_readings <= r.window:
        raise bad("radar.window", "need 1 <= keep <= window and 1 <= min_readings <= window")
    if not r.max_climb_rate > 0 or r.margin < 0:
        raise bad("radar.max_climb_rate", "need max_climb_rate > 0 and margin >= 0")
    if not r.frame_period > 0:
        raise bad("radar.frame_period", f"must be > 0, got {r.frame_period}")
    sf = cfg.safety
    for k in ("stale_timeout", "land_rate", "envelope_u"):
        if not getattr(sf, k) > 0:
            raise bad(f"safety.{k}", f"must be > 0, got {getattr(sf, k)}")
    for k in ("zero_s", "descent_s", "land_hold_s", "land_timeout_s"):
        if getattr(sf, k) < 0:
            raise bad(f"safety.{k}", f"must be >= 0, got {getattr(sf, k)}")
    if not -m.u_max <= sf.descent_u <= 0:
        raise bad("safety.descent_u", f"must be in [-u_max, 0] V, got {sf.descent_u}")
    if sf.envelope_u > m.u_max:
        raise bad("safety.envelope_u", f"must be <= u_max ({m.u_max}), got {sf.envelope_u}")
    if sf.resume_valid < 1:
        raise bad("safety.resume_valid", f"must be >= 1, got {sf.resume_valid}")
    if not sf.envelope[0] < sf.envelope[1]:
        raise bad("safety.envelope", f"need min < max, got {list(sf.envelope)}")
    if not sf.envelope[0] <= sf.land_altitude <= sf.envelope[1]:
        raise bad("safety.land_altitude", "must lie inside the envelope")
    w = cfg.watchdog
    if w.timeout is not None and not 0 < w.timeout <= 10:
        raise bad("watchdog.timeout", f"must be in (0, 10] s, got {w.timeout}")
    if not w.start_timeout > 0:
        raise bad("watchdog.start_timeout", f"must be > 0, got {w.start_timeout}")
    lp = cfg.loop
    if lp.deadline_slack < 0:
        raise bad("loop.deadline_slack", f"must be >= 0, got {lp.deadline_slack}")
    if not -1 <= lp.command_port <= 65535:
        raise bad("loop.command_port", f"must be -1 (off), 0 (any) or a port, got "
                  f"{lp.command_port}")
    if not lp.fsync_interval > 0:
        raise bad("loop.fsync_interval", f"must be > 0, got {lp.fsync_interval}")
    if not -20 <= lp.nice <= 19:
        raise bad("loop.nice", f"must be -20..19, got {lp.nice}")
    if not 0 <= lp.rt_priority <= 89:
        raise bad("loop.rt_priority", f"must be 0 (none) .. 89 (the watchdog runs 10 higher), "
                  f"got {lp.rt_priority}")

"""Actuator outputs: two motors (PWM + direction, DRV8835 PHASE/ENABLE) and the servo.

Every output backend offers

    apply(cmd)      one `blimp.actuator.ActuatorCommand` (servo angle, duty of both motors)
    off()           motors to zero, servo to neutral (the safe state)
    close()         off(), then release the pins

`GpioOutputs` drives the pins through gpiozero: motors as `PWMOutputDevice` (or pigpio's
hardware PWM where the pin has a channel and the pigpio factory is in use), direction pins as
`DigitalOutputDevice` held at their configured level (the thrust direction is the servo's job),
the servo as `gpiozero.Servo` with 500-2500 us pulses at 50 Hz. `RecordingOutputs` appends
every command to a file that other processes can read and write (the watchdog tests).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any, Protocol

from hardware.config import HARDWARE_PWM_PINS, BlimpConfig
from nbcore.errors import UserError


class Outputs(Protocol):
    def apply(self, cmd: Any) -> None: ...

    def off(self) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Applied:
    """What the outputs were last set to."""

    duty: tuple[float, float]
    servo_deg: float
    pulse_us: float


def make_pin_factory(name: str) -> Any:
    """A gpiozero pin factory by name ("mock": MockFactory with PWM-capable pins)."""
    try:
        if name == "mock":
            from gpiozero.pins.mock import MockFactory

            return MockFactory(pin_class=_bounded_mock_pin_class())
        if name == "pigpio":
            from gpiozero.pins.pigpio import PiGPIOFactory
            return PiGPIOFactory()
        if name == "lgpio":
            from gpiozero.pins.lgpio import LGPIOFactory
            return LGPIOFactory()
        if name == "rpigpio":
            from gpiozero.pins.rpigpio import RPiGPIOFactory
            return RPiGPIOFactory()
        if name == "native":
            from gpiozero.pins.native import NativeFactory
            return NativeFactory()
    except ImportError as exc:
        raise UserError(f"pin factory {name!r} needs the {exc.name!r} module (on Raspberry Pi "
                        "OS: sudo apt install python3-pigpio pigpio; see hardware/README.md)"
                        ) from None
    except Exception as exc:  # noqa: BLE001 - gpiozero raises many kinds when no GPIO is there
        hint = " (is pigpiod running? sudo systemctl enable --now pigpiod)" \
            if name == "pigpio" else ""
        raise UserError(f"cannot open pin factory {name!r}: {exc}{hint}") from None
    raise UserError(f"unknown pin factory {name!r}")


MOCK_PIN_HISTORY = 64  # state changes a mock pin keeps (nothing here reads older ones)


def _bounded_mock_pin_class() -> Any:
    """gpiozero's MockPWMPin, keeping only its last `MOCK_PIN_HISTORY` state changes.

    MockPin appends every change to `states` and never drops one: over a long `fly --sim`
    (the 24 h soak: about 8 bytes per control step) that is the loop's only memory growth."""
    from gpiozero.pins.mock import MockPWMPin

    class BoundedMockPWMPin(MockPWMPin):  # type: ignore[misc]
        def _change_state(self, value: Any) -> bool:
            changed = super()._change_state(value)
            if len(self.states) > 2 * MOCK_PIN_HISTORY:
                del self.states[:-MOCK_PIN_HISTORY]
            return changed

    return BoundedMockPWMPin


class _HardwarePWM:
    """One motor on pigpio's hardware PWM (the BCM PWM peripheral), through the pin factory's
    own pigpio connection. duty in [0, 1]."""

    def __init__(self, factory: Any, pin: int, frequency: float) -> None:
        self._pi = factory.connection
        self.pin = pin
        self.frequency = int(frequency)
        self.value = 0.0
        self._pi.hardware_PWM(pin, self.frequency, 0)

    def set(self, duty: float) -> None:
        self.value = duty
        self._pi.hardware_PWM(self.pin, self.frequency, int(round(duty * 1_000_000)))

    def close(self) -> None:
        self.set(0.0)
        self._pi.write(self.pin, 0)


class _SoftPWM:
    def __init__(self, factory: Any, pin: int, frequency: float) -> None:
        from gpiozero import PWMOutputDevice

        self.dev = PWMOutputDevice(pin, frequency=frequency, initial_value=0.0,
                                   pin_factory=factory)
        self.pin = pin

    @property
    def value(self) -> float:
        return float(self.dev.value)

    def set(self, duty: float) -> None:
        self.dev.value = duty

    def close(self) -> None:
        self.dev.value = 0.0
        self.dev.close()


class GpioOutputs:
    """The blimp's outputs on GPIO pins (gpiozero)."""

    def __init__(self, cfg: BlimpConfig, factory: Any | None = None) -> None:
        from gpiozero import DigitalOutputDevice, Servo

        self.cfg = cfg
        self.factory = factory if factory is not None else make_pin_factory(cfg.pins.factory)
        p, m, s = cfg.pins, cfg.motors, cfg.servo
        self._devices: list[Any] = []
        try:
            self.dir1 = DigitalOutputDevice(p.motor1_dir, initial_value=m.motor1_reverse,
                                            pin_factory=self.factory)
            self._devices.append(self.dir1)
            self.dir2 = DigitalOutputDevice(p.motor2_dir, initial_value=m.motor2_reverse,
                                            pin_factory=self.factory)
            self._devices.append(self.dir2)
            self.motor1 = self._motor(p.motor1_pwm)
            self._devices.append(self.motor1)
            self.motor2 = self._motor(p.motor2_pwm)
            self._devices.append(self.motor2)
            self._frame_s = 1.0 / s.frequency
            self.servo = Servo(p.servo, initial_value=0.0, min_pulse_width=s.min_us * 1e-6,
                               max_pulse_width=s.max_us * 1e-6, frame_width=self._frame_s,
                               pin_factory=self.factory)
            self._devices.append(self.servo)
        except UserError:
            self._close_devices()
            raise
        except Exception as exc:  # noqa: BLE001 - pin conflicts, no GPIO, ...
            self._close_devices()
            raise UserError(f"cannot set up the GPIO outputs: {exc}") from None
        self.last: Applied | None = None
        self._closed = False
        self.set_servo(s.neutral_deg)

    @property
    def hardware_pwm(self) -> bool:
        return isinstance(self.motor1, _HardwarePWM)

    def _motor(self, pin: int) -> Any:
        m = self.cfg.motors
        if m.hardware_pwm and pin in HARDWARE_PWM_PINS and \
                type(self.factory).__name__ == "PiGPIOFactory":
            return _HardwarePWM(self.factory, pin, m.pwm_frequency)
        return _SoftPWM(self.factory, pin, m.pwm_frequency)

    def pulse_of(self, angle_deg: float) -> float:
        s = self.cfg.servo
        a = min(max(float(angle_deg), 0.0), 180.0)
        return s.min_us + (s.max_us - s.min_us) * a / 180.0

    def set_servo(self, angle_deg: float) -> float:
        us = self.pulse_of(angle_deg)
        self.servo.pulse_width = us * 1e-6
        return us

    def set_motors(self, d1: float, d2: float) -> tuple[float, float]:
        cap = self.cfg.motors.max_duty
        d1 = min(max(float(d1), 0.0), cap)
        d2 = min(max(float(d2), 0.0), cap)
        self.motor1.set(d1)
        self.motor2.set(d2)
        return d1, d2

    def apply(self, cmd: Any) -> None:
        duty = self.set_motors(*cmd.duty)
        us = self.set_servo(cmd.servo_deg)
        self.last = Applied(duty, float(cmd.servo_deg), us)

    def off(self) -> None:
        duty = self.set_motors(0.0, 0.0)
        neutral = self.cfg.servo.neutral_deg
        us = self.set_servo(neutral)
        self.last = Applied(duty, neutral, us)

    def pin_states(self) -> dict[str, float]:
        """Pin name -> state as the pin factory reports it (duty for PWM pins)."""
        p = self.cfg.pins
        f = self.factory
        return {name: float(f.pin(num).state) for name, num in (
            ("motor1_pwm", p.motor1_pwm), ("motor1_dir", p.motor1_dir),
            ("motor2_pwm", p.motor2_pwm), ("motor2_dir", p.motor2_dir), ("servo", p.servo))}

    def close(self) -> None:
        if self._closed:
            return
        try:
            self.off()
        finally:
            self._closed = True
            self._close_devices()

    def _close_devices(self) -> None:
        for d in reversed(self._devices):
            try:
                d.close()
            except Exception:  # noqa: BLE001,S110 - best effort while shutting down
                pass
        self._devices.clear()


# ---------------------------------------------------------------------------- recording


RECORD_COLUMNS = ("mono", "pid", "source", "duty1", "duty2", "servo_deg")


class RecordingOutputs:
    """Appends each command to `path` (one line, one `write` on an O_APPEND descriptor, so
    lines of several processes never interleave): `mono,pid,source,duty1,duty2,servo_deg`, with
    `mono` the system-wide CLOCK_MONOTONIC. Passes the command on to `inner` when given."""

    def __init__(self, path: str | os.PathLike[str], inner: Outputs | None = None, *,
                 source: str = "loop", neutral_deg: float = 90.0) -> None:
        self.path = os.fspath(path)
        self.inner = inner
        self.source = source
        self.neutral_deg = neutral_deg
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def _record(self, d1: float, d2: float, servo: float) -> None:
        line = f"{time.monotonic():.6f},{os.getpid()},{self.source},{d1:.6f},{d2:.6f}," \
               f"{servo:.3f}\n"
        os.write(self._fd, line.encode())

    def apply(self, cmd: Any) -> None:
        if self.inner is not None:
            self.inner.apply(cmd)
        self._record(cmd.duty[0], cmd.duty[1], cmd.servo_deg)

    def off(self) -> None:
        if self.inner is not None:
            self.inner.off()
        self._record(0.0, 0.0, self.neutral_deg)

    def close(self) -> None:
        if self._fd < 0:
            return
        try:
            if self.inner is not None:
                self.inner.close()
            self._record(0.0, 0.0, self.neutral_deg)
        finally:
            os.close(self._fd)
            self._fd = -1


def read_records(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The lines of a `RecordingOutputs` file (incomplete last line ignored).

    A writer killed by SIGKILL inside its `write` can leave the first part of its last
    record: Linux copies a write into the page cache page by page and stops at a page
    boundary when a fatal signal is pending, so the next process's line then follows the cut
    record on the same line. Such a line (more than six fields, or a first field with two
    points) is split at the page boundary inside it; the cut record (the dead writer's last)
    is dropped, the one after it kept. (A cut within the first field's integer digits glues
    into one number and is not told apart.)"""
    page = os.sysconf("SC_PAGE_SIZE")
    out = []
    at = 0                                           # the line's offset in the file
    with open(path, "rb") as fh:
        for raw in fh:
            if not raw.endswith(b"\n"):
                break
            start, at = at, at + len(raw)
            fields = raw.decode().strip().split(",")
            if len(fields) != 6 or fields[0].count(".") != 1:
                cut = -start % page                  # to the next page boundary
                fields = raw[cut:].decode().strip().split(",")
                if not 0 < cut < len(raw) or len(fields) != 6:
                    raise ValueError(f"{os.fspath(path)}: malformed record at byte {start}")
            mono, pid, source, d1, d2, servo = fields
            out.append({"mono": float(mono), "pid": int(pid), "source": source,
                        "duty1": float(d1), "duty2": float(d2), "servo_deg": float(servo)})
    return out


class NullOutputs:
    """No outputs at all (a dry run)."""

    def apply(self, cmd: Any) -> None:
        pass

    def off(self) -> None:
        pass

    def close(self) -> None:
        pass


# ---------------------------------------------------------------------------- out of process


def open_outputs(cfg: BlimpConfig, spec: str) -> Any:
    """The outputs `--outputs SPEC` names: `gpio` (the configured pin factory), `record:PATH`
    (gpio on mock pins plus a command record other processes can read), or `none`."""
    if spec == "none":
        return NullOutputs()
    if spec.startswith("record:"):
        path = spec[len("record:"):]
        if not path:
            raise UserError("--outputs record:PATH needs a path")
        inner = GpioOutputs(cfg, make_pin_factory("mock"))
        return RecordingOutputs(path, inner, neutral_deg=cfg.servo.neutral_deg)
    return GpioOutputs(cfg)


def zero_pigpio(cfg: BlimpConfig, pi: Any | None = None) -> None:
    """Motors to zero and servo to neutral straight through pigpiod (any process may do it:
    pigpiod holds the outputs, not the process that set them)."""
    if pi is None:
        import pigpio  # only on the Pi, with pigpiod

        pi = pigpio.pi()
        if not pi.connected:
            raise UserError("cannot reach pigpiod (sudo systemctl enable --now pigpiod)")
    p, s = cfg.pins, cfg.servo
    for pin in (p.motor1_pwm, p.motor2_pwm):
        if pin in HARDWARE_PWM_PINS:
            try:
                pi.hardware_PWM(pin, 0, 0)
            except Exception:  # noqa: BLE001,S110 - not in hardware mode: fine
                pass
        pi.set_PWM_dutycycle(pin, 0)
        pi.write(pin, 0)
    frame_us = 1e6 / s.frequency
    neutral_us = s.min_us + (s.max_us - s.min_us) * s.neutral_deg / 180.0
    pi.set_PWM_frequency(p.servo, int(s.frequency))
    rng = pi.get_PWM_range(p.servo)
    pi.set_PWM_dutycycle(p.servo, int(round(neutral_us / frame_us * rng)))

"""Hardware in the loop on a PC: the simulated blimp, simulated radar frames, injected faults.

`fly --sim` runs the on-board loop unchanged; only three objects are swapped:

- the clock: `hardware.clock.VirtualClock` (faster than real time) or the monotonic clock;
- the frame source: `SimRadar`, a `radar.source` frame source that renders a Position2Go frame
  (`radar.simulate.FrameSimulator`) every 150 ms of the clock at the simulated blimp's altitude,
  which then goes through the real pipeline and filter;
- the outputs: `SimOutputs` passes every command to the real gpiozero outputs (on mock pins)
  and to the blimp, `blimp.sim.BlimpSimulator` (the authors' 30 Hz model with the actuator's
  dead zone and servo travel), which holds it until the next command.

Faults (`FaultPlan`): windows of clock time, or random bursts, of dropped frames ("drop": the
radar stays silent), frames with no floor in them ("noise": the pipeline finds nothing) and
frames at a wrong range ("spike": the filter must reject them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

FAULT_KINDS = ("drop", "noise", "spike")          # also drawn at random (--sim-fault-rate)
# only in --sim-faults windows: the device is unplugged (the source ends) or a read raises
WINDOW_KINDS = (*FAULT_KINDS, "unplug", "raise")


class SimWorld:
    """The simulated blimp on the loop's clock; the command is held between calls."""

    def __init__(self, clock: Any, *, h0: float = 1.0, plant: Any = None,
                 actuator: Any = None, floor: float = 0.0) -> None:
        from blimp.sim import BlimpSimulator

        self.clock = clock
        self.floor = float(floor)
        self.sim = BlimpSimulator(plant, h0=h0, actuator=actuator)
        self.t = clock.now()
        self.u = 0.0
        self.h = self.sim.altitude
        self.v = 0.0
        self.floor_hits = 0

    def advance_to(self, t: float) -> float:
        dt = t - self.t
        if dt > 0:
            h0 = self.h
            h = self.sim.advance(self.u, dt)
            if not math.isfinite(h * h):
                # SPEC section 5's rule: the squared error of the altitude left float64
                from nbcore.errors import Diverged

                raise Diverged(f"the simulated flight diverged at t = {self.sim.t:.1f} s: its "
                               "altitude (squared) left float64, SPEC section 5; check the "
                               "plant")
            if h < self.floor:       # resting on the floor: the linear model knows no floor
                self.sim.reset(h0=self.floor)
                h = self.floor
                self.floor_hits += 1
            self.h = h
            self.v = (h - h0) / dt
            self.t = t
        return self.h

    def set_u(self, u: float) -> None:
        self.advance_to(self.clock.now())
        self.u = float(u)

    @property
    def altitude(self) -> float:
        return self.advance_to(self.clock.now())


@dataclass
class FaultPlan:
    """Which frames go wrong: fixed `windows` [(t_start, t_end, kind)] in clock seconds since
    the start, and/or random bursts starting with probability `rate` per frame."""

    windows: list[tuple[float, float, str]] = field(default_factory=list)
    rate: float = 0.0
    seed: int = 0
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(WINDOW_KINDS, 0))

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng([self.seed, 0xFA17])
        self._burst: tuple[str, int] | None = None

    def fault(self, t: float) -> str | None:
        for a, b, kind in self.windows:
            if a <= t < b:
                self.counts[kind] += 1
                return kind
        if self.rate <= 0:
            return None
        if self._burst is None and self._rng.random() < self.rate:
            kind = FAULT_KINDS[int(self._rng.integers(len(FAULT_KINDS)))]
            # drops long enough to go stale sometimes (mean 8 frames = 1.2 s), short others
            mean = {"drop": 8.0, "noise": 4.0, "spike": 1.5}[kind]
            self._burst = (kind, int(self._rng.geometric(1.0 / mean)))
        if self._burst is None:
            return None
        kind, left = self._burst
        self._burst = (kind, left - 1) if left > 1 else None
        self.counts[kind] += 1
        return kind


def parse_faults(text: str) -> list[tuple[float, float, str]]:
    """'drop:20-24,noise:40-41.5' -> [(20, 24, 'drop'), (40, 41.5, 'noise')]."""
    from nbcore.errors import UserError

    out = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            kind, span = part.split(":")
            a, b = (float(x) for x in span.split("-"))
        except ValueError:
            raise UserError(f"--sim-faults: expected KIND:START-END, got {part!r}") from None
        if kind not in WINDOW_KINDS:
            raise UserError(f"--sim-faults: unknown fault {kind!r} (one of "
                            f"{', '.join(WINDOW_KINDS)})")
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise UserError(f"--sim-faults: need START < END, got {part!r}")
        out.append((a, b, kind))
    return out


class SimRadar:
    """A `radar.source` frame source: a frame every `params.frame_period` of the clock, rendered
    at the world's altitude and range rate."""

    def __init__(self, world: SimWorld, clock: Any, *, params: Any = None, scene: Any = None,
                 seed: int = 0, faults: FaultPlan | None = None) -> None:
        from radar.frames import RadarParams
        from radar.simulate import FrameSimulator, Scene

        self.params = params or RadarParams()
        self.scene = scene or Scene(snr_db=10.0)
        self.world, self.clock = world, clock
        self.faults = faults or FaultPlan()
        self._sim = FrameSimulator(self.params, self.scene)
        self._empty = FrameSimulator(self.params, self.scene.without_floor())
        self._rng = np.random.default_rng([seed, 0x5AD])
        self.t0 = clock.now()
        self._n = 1
        self.skipped = 0
        self.frames = 0

    def background(self, n: int = 100) -> np.ndarray:
        """A calibration of this simulated sensor (what `radar calibrate` would measure)."""
        from radar.calibration import background_from
        from radar.simulate import simulate_recording

        rec = simulate_recording(self.params, self.scene.without_floor(), np.ones(n),
                                 np.zeros(n), seed=int(self._rng.integers(2**31)))
        return background_from(rec)

    def read_frame(self, timeout: float | None = None) -> Any:
        from radar.frames import Frame

        clock = self.clock
        limit = None if timeout is None else clock.now() + timeout
        while True:
            t_next = self.t0 + self._n * self.params.frame_period
            if limit is not None and t_next > limit:
                clock.sleep_until(limit)
                return None
            clock.sleep_until(t_next)
            n = self._n
            self._n += 1
            fault = self.faults.fault(t_next - self.t0)
            if fault == "drop":
                self.skipped += 1
                continue
            if fault == "unplug":
                from radar.source import SourceEnded

                raise SourceEnded("radar port vanished (simulated unplug)")
            if fault == "raise":
                raise OSError(5, "Input/output error (simulated read fault)")
            h = self.world.advance_to(max(t_next, clock.now()))
            v = self.world.v
            if fault == "noise":
                iq = self._empty.frame(1.0, 0.0, self._rng)
            elif fault == "spike":
                iq = self._sim.frame(float(self._rng.uniform(0.3, 3.9)), 0.0, self._rng)
            else:
                iq = self._sim.frame(max(h, 0.05), v, self._rng)
            self.frames += 1
            return Frame(iq, t_next - self.t0, n)

    def close(self) -> None:
        pass


class SimOutputs:
    """The real outputs (on mock pins), and the command into the simulated blimp."""

    def __init__(self, inner: Any, world: SimWorld) -> None:
        self.inner, self.world = inner, world

    def apply(self, cmd: Any) -> None:
        self.inner.apply(cmd)
        self.world.set_u(cmd.u if cmd.duty[0] > 0 or cmd.duty[1] > 0 else 0.0)

    def off(self) -> None:
        self.inner.off()
        self.world.set_u(0.0)

    def close(self) -> None:
        self.inner.close()
        self.world.set_u(0.0)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

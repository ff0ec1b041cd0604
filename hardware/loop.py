"""The closed loop: radar -> filter -> controller -> actuator mapping -> outputs, at 5 Hz.

One tick every `dt` (the network's), deadlines on the loop's clock (`time.monotonic` on the
Pi, a virtual clock in `fly --sim`): tick k is due at t0 + k dt. Between ticks the loop waits
inside the radar input, processing frames as they arrive, feeding the watchdog and polling the
command port at each wake-up. At the tick:

1. the command port's requests (set-point, schedule, land, stop);
2. h_ref from the schedule (or the port's set-point, or the landing ramp);
3. the altitude and whether it is fresh; the safety supervisor's override, if any;
4. otherwise u = controller.step(h_ref - altitude);
5. `blimp.actuator.ActuatorMapping` -> servo angle and duty; the outputs; one log line.

A tick that starts later than dt after its deadline skips the missed ticks (no burst of
catch-up steps: the controller's state assumes dt between steps) and counts them as deadline
misses; a tick applied later than `loop.deadline_slack` after its deadline counts as one too.

Between ticks (after the outputs, the log line and the heartbeat) the garbage collector runs
(`hardware.realtime.TickGC`: never inside a step); the log line is only queued (the flight
log's own threads write and fsync it, so a slow disk never delays a heartbeat).

Every way out - the end, land, stop, radar gone, an exception, SIGINT, SIGTERM, SIGHUP - goes
through one `finally`: motors off, servo neutral, the summary written, the watchdog disarmed,
the log drained and fsync'd. The exit code says why (`EXIT_CODES`). The summary carries the
tracking figures (`TrackingStats`): RMSAE and the share of ticks within +-0.2 m of h_ref,
against the true altitude in simulation and, on board, the radar altitude of fresh ticks.
"""

from __future__ import annotations

import math
import signal
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

from hardware.config import BlimpConfig
from hardware.realtime import TickGC
from hardware.safety import Supervisor
from nbcore.fileio import finite

EXIT_OK = 0            # schedule or --duration done, or landed
EXIT_USAGE = 2         # bad input (UserError)
EXIT_STOPPED = 4       # `stop` from the command port
EXIT_RADAR_LOST = 5    # the radar ended (unplugged, a read raised) or hung (no frame through
#                        the safe descent), and the safe descent is over
EXIT_WATCHDOG = 6      # the watchdog process is gone
EXIT_DIVERGED = 7      # --sim: the simulated blimp's altitude left float64 (SPEC section 5)
EXIT_INTERNAL = 70     # an unexpected exception (a bug): traceback on stderr
#: exit code -> meaning (SIGINT 130, SIGTERM 143, SIGHUP 129: 128 + the signal)
EXIT_CODES = {EXIT_OK: "done", EXIT_USAGE: "bad input", EXIT_STOPPED: "stopped by command",
              EXIT_RADAR_LOST: "radar lost", EXIT_WATCHDOG: "watchdog lost",
              EXIT_DIVERGED: "simulation diverged",
              EXIT_INTERNAL: "internal error", 128 + signal.SIGINT: "SIGINT",
              128 + signal.SIGTERM: "SIGTERM", 128 + signal.SIGHUP: "SIGHUP"}


class FlightSignal(BaseException):
    """Raised from the signal handler so that the loop unwinds wherever it is."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class Schedule:
    """Waypoints held `hold` seconds each; the last one holds to the end."""

    def __init__(self, waypoints: tuple[float, ...], hold: float) -> None:
        self.waypoints = tuple(float(w) for w in waypoints)
        self.hold = float(hold)

    @property
    def duration(self) -> float:
        return len(self.waypoints) * self.hold

    def __call__(self, t: float) -> float:
        i = min(int(math.floor(t / self.hold + 1e-9)), len(self.waypoints) - 1)
        return self.waypoints[max(i, 0)]


class TimingStats:
    """Lateness of ticks (applied minus due) and period jitter, in constant memory."""

    BIN = 1e-4          # s, histogram resolution
    NBINS = 5000        # up to 0.5 s; later ones land in the last bin

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.n = 0
        self.sum = self.max = 0.0
        self.jitter_max = self.jitter_sumsq = 0.0
        self.n_jitter = 0
        self.hist = [0] * self.NBINS

    def add(self, lateness: float, period: float | None) -> None:
        self.n += 1
        late = max(lateness, 0.0)
        self.sum += late
        self.max = max(self.max, late)
        self.hist[min(int(late / self.BIN), self.NBINS - 1)] += 1
        if period is not None:
            j = period - self.dt
            self.n_jitter += 1
            self.jitter_sumsq += j * j
            self.jitter_max = max(self.jitter_max, abs(j))

    def percentile(self, q: float) -> float:
        if not self.n:
            return 0.0
        target = q / 100.0 * self.n
        acc = 0
        for i, c in enumerate(self.hist):
            acc += c
            if acc >= target:
                return min((i + 1) * self.BIN, self.max)
        return self.NBINS * self.BIN

    def summary(self) -> dict[str, float]:
        return {
            "lateness_mean_ms": 1e3 * self.sum / self.n if self.n else 0.0,
            "lateness_p50_ms": 1e3 * self.percentile(50),
            "lateness_p99_ms": 1e3 * self.percentile(99),
            "lateness_max_ms": 1e3 * self.max,
            "period_jitter_rms_ms": 1e3 * math.sqrt(self.jitter_sumsq / self.n_jitter)
            if self.n_jitter else 0.0,
            "period_jitter_max_ms": 1e3 * self.jitter_max,
        }


class TrackingStats:
    """RMSAE and time within the band of h_ref, in constant memory (blimp.metrics' definitions:
    every tick counts, from the first)."""

    def __init__(self, source: str, band: float) -> None:
        self.source, self.band = source, band
        self.n = self.in_band = 0
        self.sumsq = 0.0

    def add(self, h_ref: float, h: float | None) -> None:
        if h is None or not math.isfinite(h):
            return
        d = h_ref - h
        self.n += 1
        self.sumsq += d * d
        self.in_band += abs(d) <= self.band

    def summary(self) -> dict[str, Any]:
        return {"rmsae_m": math.sqrt(self.sumsq / self.n) if self.n else None,
                "time_in_band": self.in_band / self.n if self.n else None,
                "band_m": self.band, "tracking_altitude": self.source,
                "tracking_ticks": self.n}


@dataclass
class FlightResult:
    exit_code: int
    reason: str
    ticks: int = 0
    summary: dict[str, Any] = field(default_factory=dict)


class FlightLoop:
    def __init__(self, *, cfg: BlimpConfig, controller: Any, dt: float, clock: Any,
                 radar: Any, outputs: Any, log: Any, schedule: Schedule,
                 duration: float | None = None, world: Any = None, port: Any = None,
                 watchdog: Any = None, meta: dict[str, Any] | None = None,
                 notify: Any = None, install_signals: bool = True,
                 telemetry: Any = None) -> None:
        from blimp.actuator import ActuatorMapping
        from blimp.metrics import BAND

        self.cfg, self.controller, self.dt = cfg, controller, float(dt)
        self.clock, self.radar, self.outputs, self.log = clock, radar, outputs, log
        self.schedule = schedule
        self.duration = schedule.duration if duration is None else float(duration)
        self.world, self.port, self.watchdog = world, port, watchdog
        self.meta = dict(meta or {})
        self.notify = notify
        self.install_signals = install_signals
        self.telemetry = telemetry              # hardware.live: one non-blocking call a tick
        self.mapping = ActuatorMapping(cfg.actuator_config())
        self.supervisor = Supervisor(cfg.safety)
        self.stats = TimingStats(self.dt)
        self.tracking = TrackingStats("true altitude (simulation)" if world is not None else
                                      "radar altitude (fresh ticks only)", BAND)
        self.gc = TickGC()
        self.setpoint: float | None = None
        self.landing: float | None = None      # the landing ramp's current set-point
        self.land_hold = 0.0
        self.land_wait = 0.0                    # s since the landing ramp reached its end
        self.stop_requested = False
        self.t = 0.0
        self.h_ref = schedule(0.0)
        self.altitude: float | None = None
        self.u = 0.0
        self.misses = 0
        self.skipped = 0
        self.ticks = 0
        self.nan_u = 0
        self.mode_ticks: dict[str, int] = {}
        # SPEC's op counters of the controller over the whole flight: a reset (on resuming
        # after a radar fault) restarts the controller's own totals, so they are banked first.
        self.counters: dict[str, int] = {}
        self.controller_steps = 0

    # -- commands ------------------------------------------------------------------------

    def handle(self, cmd: Any) -> str:
        lo, hi = self.cfg.safety.envelope
        if cmd.name == "setpoint":
            if not lo <= cmd.value <= hi:
                raise ValueError(f"set-point {cmd.value:g} m outside the envelope "
                                 f"{lo:g}..{hi:g} m")
            if self.landing is not None:
                raise ValueError("landing: set-points are refused")
            self.setpoint = float(cmd.value)
            self._event(f"command: setpoint {cmd.value:g} m")
            return f"ok setpoint {cmd.value:g}"
        if cmd.name == "schedule":
            self.setpoint = None
            self._event("command: back to the schedule")
            return "ok schedule"
        if cmd.name == "land":
            if self.landing is None:
                start = self.altitude if self.altitude is not None else self.h_ref
                self.landing = min(max(start, self.cfg.safety.land_altitude), hi)
                self._event(f"command: land from {self.landing:.2f} m")
            return "ok land"
        if cmd.name == "stop":
            self.stop_requested = True
            self._event("command: stop")
            return "ok stop"
        if cmd.name == "status":
            import json

            return json.dumps({"t": round(self.t, 3), "mode": self.supervisor.mode,
                               "h_ref": self.h_ref, "altitude": self.altitude, "u": self.u,
                               "landing": self.landing is not None})
        raise ValueError(f"unknown command {cmd.name!r}")

    def _event(self, text: str, t: float | None = None) -> None:
        self.log.event(self.t if t is None else t, text)

    # -- the loop ------------------------------------------------------------------------

    def _beat(self) -> None:
        if self.watchdog is not None:
            self.watchdog.beat(force=True)

    def _wake(self) -> None:
        if self.watchdog is not None:
            self.watchdog.beat()
        if self.port is not None:
            self.port.poll(self.handle)

    def _reference(self) -> float:
        lo, hi = self.cfg.safety.envelope
        if self.landing is not None:
            c = self.cfg.safety
            self.landing = max(c.land_altitude, self.landing - c.land_rate * self.dt)
            return self.landing
        h = self.setpoint if self.setpoint is not None else self.schedule(self.t)
        return min(max(h, lo), hi)

    def run(self) -> FlightResult:
        old = {}
        if self.install_signals:
            for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                old[s] = signal.signal(s, raise_flight_signal)
        code, reason = EXIT_INTERNAL, "internal error"
        self.wall0 = time.monotonic()
        try:
            # the full collection before the freeze can take a while: feed the watchdog
            # before and after it
            self._beat()
            self.gc.start()
            self._beat()
            code, reason = self._run()
        except FlightSignal as sig:
            code, reason = 128 + sig.signum, f"signal {sig}"
        except Exception as exc:  # noqa: BLE001 - every failure ends in the safe state
            from hardware.watchdog import WatchdogLost
            from nbcore.errors import Diverged

            if isinstance(exc, WatchdogLost):
                code, reason = EXIT_WATCHDOG, str(exc)
            elif isinstance(exc, Diverged):
                code, reason = EXIT_DIVERGED, str(exc)
            elif isinstance(exc, OSError):       # the log's disk full, a device gone: no bug
                from nbcore.boundary import os_error_line

                code, reason = EXIT_USAGE, os_error_line(exc)
            else:
                code, reason = EXIT_INTERNAL, f"{exc.__class__.__name__}: {exc}"
                traceback.print_exc(file=sys.stderr)
        finally:
            self.gc.stop()
            summary = self._shutdown(code, reason)
            for s, h in old.items():
                signal.signal(s, h)
        return FlightResult(code, reason, self.ticks, summary)

    def _run(self) -> tuple[int, str]:
        clock, dt = self.clock, self.dt
        self.outputs.off()
        self.mapping.reset(1)
        if self.notify:
            self.notify("READY=1")
        t0 = clock.now()
        self.t0 = t0
        prev_start: float | None = None
        k = 0
        while True:
            k += 1
            due = t0 + k * dt
            if (k * dt) > self.duration + 1e-9:
                return EXIT_OK, "duration reached"
            self.radar.poll_until(due, self._wake)
            start = clock.now()
            late = start - due
            if late >= dt:
                n = int(late // dt)
                k += n
                self.skipped += n
                self.misses += n
                due = t0 + k * dt
                self._event(f"deadline: {n} tick(s) skipped ({1e3 * late:.1f} ms late)",
                            start - t0)
            self.t = start - t0
            if self.port is not None:
                self.port.poll(self.handle)
            if self.stop_requested:
                return EXIT_STOPPED, "stop command"
            self.h_ref = self._reference()
            alt, fresh = self.radar.altitude_now(start)
            self.altitude = alt if fresh else None
            override = self.supervisor.update(self.t, alt, fresh)
            for t_ev, text in self.supervisor.take_events():
                self._event(text, t_ev)
            mode = self.supervisor.mode
            if override is None:
                if self.supervisor.resumed:
                    self._bank_counters()
                    self.controller.reset()
                u = float(self.controller.step(self.h_ref - alt))
                self.controller_steps += 1
                if not math.isfinite(u):
                    self.nan_u += 1
                    raise FloatingPointError(f"controller returned {u!r}")
            else:
                u = float(override)
            cmd = self.mapping.command(u)
            self.outputs.apply(cmd)
            self.u = cmd.u
            applied = clock.now()
            lateness = applied - due
            if lateness > self.cfg.loop.deadline_slack:
                self.misses += 1
            period = None if prev_start is None else start - prev_start
            prev_start = start
            self.stats.add(lateness, period)
            self.ticks += 1
            self.mode_ticks[mode] = self.mode_ticks.get(mode, 0) + 1
            h_true = self.world.altitude if self.world is not None else None
            self.tracking.add(self.h_ref, h_true if self.world is not None else self.altitude)
            self.log.row(self.t, self.h_ref, h_true, self.altitude, fresh, cmd.u, cmd.servo_deg,
                         cmd.duty[0], dt if period is None else period,
                         self.radar.last_reason, self.radar.last_range_sd,
                         self.radar.last_background)
            if self.telemetry is not None:
                self.telemetry.step(self, cmd, h_true=h_true, fresh=fresh,
                                    stepped=override is None, lateness=lateness, period=period)
            if self.watchdog is not None:
                self.watchdog.beat()
            if self.notify:
                self.notify("WATCHDOG=1")
            self.gc.between_ticks()
            if self.landing is not None:
                done = self._landed(mode)
                if done:
                    return EXIT_OK, done
            if self.radar.ended is not None and mode == "off":
                return EXIT_RADAR_LOST, f"radar lost: {self.radar.ended}"
            # a radar that hangs (no frame at all, valid or not, through the whole safe
            # descent) is lost too; one that sends frames without a floor is waited for
            hung = self.cfg.safety.zero_s + self.cfg.safety.descent_s
            if mode == "off" and self.radar.silent_for(start) >= hung - 1e-9:
                return EXIT_RADAR_LOST, f"radar lost: no frame for " \
                    f"{self.radar.silent_for(start):.1f} s (hung)"

    def _landed(self, mode: str) -> str | None:
        c = self.cfg.safety
        if mode == "off":
            return "landed (blind: radar lost during the landing, descent over)"
        if self.landing is not None and self.landing <= c.land_altitude + 1e-9:
            if self.altitude is not None and self.altitude <= c.land_altitude + 0.15:
                self.land_hold += self.dt
            if self.land_hold >= c.land_hold_s - 1e-9:
                return "landed"
            # A controller that cannot settle this low (no integral action, a steady offset)
            # must not keep the blimp flying forever: `land` always ends with the motors off.
            self.land_wait += self.dt
            if self.land_wait >= c.land_timeout_s - 1e-9:
                alt = "unknown" if self.altitude is None else f"{self.altitude:.2f} m"
                return f"landed (timeout: {c.land_timeout_s:g} s at the end of the ramp, " \
                       f"altitude {alt}; motors off)"
        return None

    def _bank_counters(self) -> None:
        counters = getattr(self.controller, "counters", None)
        if counters is None:
            return
        for k, v in counters().items():
            self.counters[k] = self.counters.get(k, 0) + int(v)

    def _shutdown(self, code: int, reason: str) -> dict[str, Any]:
        errors = []
        try:
            self.outputs.off()
        except Exception as exc:  # noqa: BLE001
            errors.append(f"outputs.off: {exc}")
        summary: dict[str, Any] = {
            "exit_code": code, "reason": reason, "ticks": self.ticks,
            "deadline_misses": self.misses, "skipped_ticks": self.skipped,
            "duration_s": round(self.t, 3), "dt": self.dt,
            "safety_faults": self.supervisor.faults, "mode_ticks": self.mode_ticks,
            "radar_frames": getattr(self.radar, "frames", 0),
            "radar_valid_frames": getattr(self.radar, "valid_frames", 0),
            **self.tracking.summary(), **self.stats.summary(),
            "gc_max_ms": round(1e3 * self.gc.max_s, 3), **self.meta,
        }
        try:
            self._bank_counters()
            summary["counters"] = dict(self.counters)
            summary["controller_steps"] = self.controller_steps
        except Exception as exc:  # noqa: BLE001 - a summary without counters, never no shutdown
            errors.append(f"counters: {exc}")
        if errors:
            summary["shutdown_errors"] = errors
        stats = getattr(self.log, "stats", None)
        if stats is not None:
            summary.update(stats())
        if self.watchdog is not None:
            wd = self.watchdog
            summary["heartbeat_max_gap_ms"] = round(1e3 * wd.max_gap, 3)
            if wd.max_gap_end:            # seconds of wall time after the loop started
                summary["heartbeat_max_gap_end_s"] = round(wd.max_gap_end - self.wall0, 3)
            summary["watchdog_timeout_s"] = self.watchdog.timeout
        try:
            self._event(f"exit {code}: {reason}; motors off, servo neutral")
            self.log.summary(finite(summary))
        except Exception as exc:  # noqa: BLE001
            print(f"neuroblimp: cannot write the flight log: {exc}", file=sys.stderr)
        # The outputs are off: disarm before the log's last fsync, which may take long on an
        # SD card and must not look like a frozen loop.
        if self.watchdog is not None:
            self.watchdog.disarm()
        try:
            self.log.close()
        except Exception as exc:  # noqa: BLE001
            print(f"neuroblimp: cannot close the flight log: {exc}", file=sys.stderr)
        if self.notify:
            self.notify("STOPPING=1")
        if self.port is not None:
            self.port.close()
        self.radar.close()
        return summary


def raise_flight_signal(signum: int, _frame: Any) -> None:
    """The loops' signal handler: raise `FlightSignal`, ignoring further signals while the
    stack unwinds (the shutdown must run to its end)."""
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)
    raise FlightSignal(signum)


def wall_time() -> float:
    return time.monotonic()

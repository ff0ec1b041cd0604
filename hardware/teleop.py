"""`neuroblimp teleop`: drive the motor command with the keyboard over SSH (curses).

The operator sets u; each tick (0.2 s) u goes through the same actuator mapping and outputs as
in `fly`, and one row `t,u,altitude,valid` (plus `h_true` with --sim) goes to the log, which
`neuroblimp identify` reads directly. The radar is shown but the operator stays in charge (a
system identification flight needs its own inputs): a stale radar is flagged on screen, and
`x` stops the motors at once. Rows start with the first valid altitude (the filter needs
3 frames); a radar gap later leaves `altitude` empty and `valid` 0 in its rows (identify skips
them and fits the stretches between gaps). Quit (`q`), SIGINT, SIGTERM and SIGHUP (the SSH
session dropped) turn the motors off; the watchdog covers a dead or frozen process as in `fly`.

`--sim --script T:U,...` replaces the keyboard with a schedule of commands (u = U volts from
T seconds on) and needs no terminal; in simulation it runs on the virtual clock, faster than
real time, so the README's workflow (teleop -> identify -> evolve -> fly) runs without
hardware. On board the operator stays in charge: `--script` needs `--sim`.
"""

from __future__ import annotations

import argparse
import curses
import math
import signal
import sys
from typing import Any

from nbcore.errors import UserError

KEYS_HELP = "Up/k +step  Down/j -step  PgUp/PgDn +-0.5 V  space/0 zero  x stop  q quit"


def run(args: argparse.Namespace) -> int:
    from hardware.realtime import single_threaded_math

    math_note = single_threaded_math()             # before numpy's import (hardware/realtime)
    from blimp.actuator import ActuatorMapping
    from hardware.clock import MonotonicClock, VirtualClock
    from hardware.config import load_config
    from hardware.flightlog import FlightLog, default_log_path
    from hardware.live.station import open_live
    from hardware.loop import FlightSignal, raise_flight_signal
    from hardware.outputs import open_outputs
    from hardware.radar_input import RadarInput, build_pipeline, open_device
    from hardware.realtime import TickGC, current, raise_priority
    from hardware.watchdog import Watchdog, timeout_for, watchdog_outputs

    cfg = load_config(args.config)
    if args.sim:
        cfg = cfg.with_("pins", factory="mock")
    if not 0.01 <= args.dt <= 5 or not 0 < args.step <= cfg.motors.u_max:
        raise UserError("need 0.01 <= --dt <= 5 and 0 < --step <= u_max")
    script = None
    if args.script is not None:
        if not args.sim:
            raise UserError("--script needs --sim: on board the operator stays in charge")
        script = parse_script(args.script, cfg.motors.u_max)
    duration = args.duration
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise UserError(f"--duration must be > 0 s, got {duration}")
    if script is not None and duration is None:
        duration = script[-1][0] + 10.0
    log_path = default_log_path(args.log)
    from nbcore.outputs import claim

    claim([log_path], force=True, inputs=[args.config])
    if log_path.exists() and not args.force:
        raise UserError("log exists; choose a new name or --force", where=str(log_path))
    wd_timeout = timeout_for(cfg, args.dt)
    clock: Any = VirtualClock() if script is not None else MonotonicClock()
    sched = current() if clock.virtual else raise_priority(cfg.loop.nice, cfg.loop.rt_priority)
    opened: list[Any] = []
    world = None
    code = 0
    try:
        outputs = open_outputs(cfg, args.outputs)
        opened.append(outputs)
        if args.sim:
            from hardware.sim import SimOutputs, SimRadar, SimWorld

            world = SimWorld(clock, h0=args.sim_h0, actuator=cfg.actuator_config())
            source = SimRadar(world, clock, seed=args.seed)
            pipeline, flt = build_pipeline(cfg, source.params, source.background())
            outputs = SimOutputs(outputs, world)
        else:
            source = open_device(cfg, args.radar)
            pipeline, flt = build_pipeline(cfg, source.params)
        radar = RadarInput(source, pipeline, flt, clock, stale_timeout=cfg.safety.stale_timeout)
        opened.append(radar)
        columns = ("t", "u", "altitude", "valid") + (("h_true",) if args.sim else ())
        log = FlightLog(log_path, meta={"teleop": True, "sim": bool(args.sim), "dt": args.dt},
                        columns=columns, overwrite=args.force,
                        fsync_interval=cfg.loop.fsync_interval)
        opened.append(log)
        if math_note:
            log.event(0.0, math_note)
        live = open_live(args, net=None, radar=radar, log=log, port=None, source="teleop",
                         meta={"sim": bool(args.sim), "dt": args.dt, "teleop": True,
                               "envelope": list(cfg.safety.envelope)})
        opened.append(live)
        log = live.log
        watchdog = None
        if cfg.watchdog.enabled and not args.no_watchdog:
            watchdog = Watchdog(outputs=watchdog_outputs(cfg, args.outputs, args.sim),
                                timeout=wd_timeout, config=args.config,
                                log=str(log_path), start_timeout=cfg.watchdog.start_timeout,
                                rt_priority=sched.watchdog_rt_priority())
        mapping = ActuatorMapping(cfg.actuator_config())
        old = {s: signal.signal(s, raise_flight_signal)
               for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        state: dict[str, Any] = {"rows": 0, "reason": "quit"}
        drive = Drive(args.dt, clock, radar, outputs, mapping, log, world, watchdog, state,
                      live)
        drive.gc = TickGC()
        try:
            drive.gc.start()
            if script is not None:
                _scripted(drive, script, duration)
            else:
                curses.wrapper(_ui, args, cfg, drive, duration)
        except FlightSignal as sig:
            code = 128 + sig.signum
            state["reason"] = f"signal {sig}"
        finally:
            drive.gc.stop()
            try:
                outputs.off()
            finally:
                for s, h in old.items():
                    signal.signal(s, h)
                log.event(state.get("t", 0.0), f"exit {code}: {state['reason']}; motors off")
                if live.telemetry is not None:
                    live.telemetry.end({"exit_code": code, "reason": state["reason"],
                                        "rows": state["rows"]})
                if watchdog is not None:
                    watchdog.disarm()
    finally:
        for obj in reversed(opened):
            try:
                obj.close()
            except Exception:  # noqa: BLE001,S110
                pass
        sched.restore()
    print(f"neuroblimp teleop: {state['reason']}; {state['rows']} rows in {log_path}",
          file=sys.stderr)
    return code


def parse_script(text: str, u_max: float) -> list[tuple[float, float]]:
    """'0:0.8,6:-0.8,12:0' -> [(0, 0.8), (6, -0.8), (12, 0)]: u from each time on."""
    out: list[tuple[float, float]] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            t_s, u_s = part.split(":")
            t, u = float(t_s), float(u_s)
        except ValueError:
            raise UserError(f"--script: expected T:U (seconds:volts), got {part!r}") from None
        if not (math.isfinite(t) and math.isfinite(u)) or t < 0 or abs(u) > u_max:
            raise UserError(f"--script: need T >= 0 and |U| <= u_max ({u_max:g} V), "
                            f"got {part!r}")
        if out and t <= out[-1][0]:
            raise UserError(f"--script: times must increase, got {part!r} after "
                            f"{out[-1][0]:g}:{out[-1][1]:g}")
        out.append((t, u))
    if not out:
        raise UserError("--script is empty")
    return out


class Drive:
    """One teleop tick at a time, the same for the keyboard and a script: wait for the tick
    (processing radar frames, feeding the watchdog), apply u through the actuator mapping,
    log the row, and show it to the ground station when one is open (`--live`)."""

    def __init__(self, dt: float, clock: Any, radar: Any, outputs: Any, mapping: Any,
                 log: Any, world: Any, watchdog: Any, state: dict[str, Any],
                 live: Any = None) -> None:
        self.dt, self.clock, self.radar, self.outputs = dt, clock, radar, outputs
        self.mapping, self.log, self.world, self.watchdog = mapping, log, world, watchdog
        self.state, self.live = state, live
        self.gc: Any = None              # a hardware.realtime.TickGC, run between ticks
        self.beat = watchdog.beat if watchdog is not None else None
        self.k = 0
        self.outputs.off()
        self.mapping.reset(1)
        self.t0 = clock.now()

    def wait(self) -> float:
        """Wait for the next tick; its time since the start."""
        self.k += 1
        due = self.t0 + self.k * self.dt
        self.radar.poll_until(due, self.beat)
        now = self.clock.now()
        if now - due >= self.dt:                    # fell behind: skip, do not burst
            self.k += int((now - due) // self.dt)
        self.now, self.due = now, due
        return now - self.t0

    def page_stop(self) -> bool:
        """The ground station's commands since the last tick; True when it asked to stop."""
        if self.live is None or self.live.port is None:
            return False
        self.live.port.poll(lambda c: _page_command(c, self.state))
        if self.state.get("page_stop"):
            self.state["reason"] = "stop from the ground station"
            return True
        return False

    def url(self) -> str | None:
        st = self.live.station if self.live is not None else None
        return f"{st.url}#token={st.token}" if st is not None else None

    def apply(self, u: float) -> tuple[Any, float | None, bool]:
        t = self.now - self.t0
        self.state["t"] = t
        alt, fresh = self.radar.altitude_now(self.now)
        cmd = self.mapping.command(u)
        self.outputs.apply(cmd)
        cells = [f"{t:.3f}", f"{cmd.u:.4f}", "" if alt is None or not fresh else f"{alt:.4f}",
                 str(int(fresh))]
        if self.world is not None:
            cells.append(f"{self.world.altitude:.4f}")
        # rows from the first valid altitude on
        self.state["started"] = self.state.get("started") or fresh
        if self.state["started"]:
            self.log.raw_row(cells)
            self.state["rows"] += 1
        if self.beat is not None:
            self.watchdog.beat(force=True)
        if self.live is not None and self.live.telemetry is not None:
            self.live.telemetry.teleop_step(
                t, cmd, alt, fresh, self.world.altitude if self.world is not None else None,
                self.now - self.due)
        if self.gc is not None:
            self.gc.between_ticks()
        return cmd, alt, fresh


def _scripted(drive: Drive, script: list[tuple[float, float]], duration: float) -> None:
    i = 0
    while True:
        t = drive.wait()
        if t > duration + 1e-9 or drive.page_stop():
            if not drive.state.get("page_stop"):
                drive.state["reason"] = "script done"
            drive.outputs.off()
            return
        while i + 1 < len(script) and script[i + 1][0] <= t + 1e-9:
            i += 1
        drive.apply(script[i][1] if script[i][0] <= t + 1e-9 else 0.0)


def _ui(scr: Any, args: argparse.Namespace, cfg: Any, drive: Drive,
        duration: float | None) -> None:
    curses.curs_set(0)
    scr.nodelay(True)
    scr.keypad(True)
    u_max = cfg.motors.u_max
    u = 0.0
    state = drive.state
    while True:
        t = drive.wait()
        quit_ = duration is not None and t > duration + 1e-9
        while True:
            ch = scr.getch()
            if ch == -1:
                break
            if ch in (curses.KEY_UP, ord("k"), ord("w")):
                u += args.step
            elif ch in (curses.KEY_DOWN, ord("j"), ord("s")):
                u -= args.step
            elif ch == curses.KEY_PPAGE:
                u += 0.5
            elif ch == curses.KEY_NPAGE:
                u -= 0.5
            elif ch in (ord(" "), ord("0")):
                u = 0.0
            elif ch == ord("x"):
                u = 0.0
                state["reason"] = "stop key"
                quit_ = True
            elif ch in (ord("q"), ord("Q")):
                quit_ = True
        if drive.page_stop():
            u = 0.0
            quit_ = True
        u = round(min(max(u, -u_max), u_max), 6)
        if quit_:
            drive.outputs.off()
            return
        cmd, alt, fresh = drive.apply(u)
        _draw(scr, t, cmd, alt, fresh, drive.log, state, drive.world, drive.url())


def _page_command(cmd: Any, state: dict[str, Any]) -> str:
    """The ground station's commands in teleop: the operator drives, the page can only stop."""
    if cmd.name == "stop":
        state["page_stop"] = True
        return "ok stop"
    raise ValueError("teleop: the operator drives; the page can only stop")


def _draw(scr: Any, t: float, cmd: Any, alt: float | None, fresh: bool, log: Any,
          state: dict[str, Any], world: Any, url: str | None = None) -> None:
    side = "up" if cmd.direction > 0 else "down"
    alt_s = f"{alt:.3f} m" if alt is not None and math.isfinite(alt) else "-"
    lines = [
        f"neuroblimp teleop   t = {t:7.1f} s",
        KEYS_HELP,
        "",
        f"u = {cmd.u:+.2f} V   servo {cmd.servo_deg:.0f} deg ({side})   duty {cmd.duty[0]:.3f}",
        f"altitude {alt_s}  {'valid' if fresh else 'RADAR STALE'}" +
        (f"   (true {world.altitude:.3f} m)" if world is not None else ""),
        f"log {log.path} ({state['rows']} rows)",
    ] + ([f"ground station {url} (the page can stop)"] if url else [])
    scr.erase()
    h, w = scr.getmaxyx()
    for i, line in enumerate(lines[: max(h - 1, 0)]):
        try:
            scr.addstr(i, 0, line[: max(w - 1, 0)])
        except curses.error:
            pass
    scr.refresh()

"""`neuroblimp teleop`: drive the motor command with the keyboard over SSH (curses).

The operator sets u; each tick (0.2 s) u goes through the same actuator mapping and outputs as
in `fly`, and one row `t,u,altitude,valid` (plus `h_true` with --sim) goes to the log, which
`neuroblimp identify` reads directly. The radar is shown but the operator stays in charge (a
system identification flight needs its own inputs): a stale radar is flagged on screen, and
`x` stops the motors at once. Rows start with the first valid altitude (the filter needs
5 frames); a radar gap later leaves `altitude` empty in its rows (identify refuses those: a
log for identification must be gap-free). Quit (`q`), SIGINT, SIGTERM and SIGHUP (the SSH session
dropped) turn the motors off; the watchdog covers a dead or frozen process as in `fly`.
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
    from blimp.actuator import ActuatorMapping
    from hardware.clock import MonotonicClock
    from hardware.config import load_config
    from hardware.flightlog import FlightLog, default_log_path
    from hardware.loop import FlightSignal, raise_flight_signal
    from hardware.outputs import open_outputs
    from hardware.radar_input import RadarInput, build_pipeline, open_device
    from hardware.watchdog import Watchdog, watchdog_outputs

    cfg = load_config(args.config)
    if args.sim:
        cfg = cfg.with_("pins", factory="mock")
    if not 0.01 <= args.dt <= 5 or not 0 < args.step <= cfg.motors.u_max:
        raise UserError("need 0.01 <= --dt <= 5 and 0 < --step <= u_max")
    log_path = default_log_path(args.log)
    from nbcore.outputs import claim

    claim([log_path], force=True, inputs=[args.config])
    if log_path.exists() and not args.force:
        raise UserError("log exists; choose a new name or --force", where=str(log_path))
    clock = MonotonicClock()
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
        watchdog = None
        if cfg.watchdog.enabled and not args.no_watchdog:
            watchdog = Watchdog(outputs=watchdog_outputs(cfg, args.outputs, args.sim),
                                timeout=cfg.watchdog.timeout, config=args.config,
                                log=str(log_path), start_timeout=cfg.watchdog.start_timeout)
        mapping = ActuatorMapping(cfg.actuator_config())
        old = {s: signal.signal(s, raise_flight_signal)
               for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        state = {"rows": 0, "reason": "quit"}
        try:
            curses.wrapper(_ui, args, cfg, clock, radar, outputs, mapping, log, world,
                           watchdog, state)
        except FlightSignal as sig:
            code = 128 + sig.signum
            state["reason"] = f"signal {sig}"
        finally:
            try:
                outputs.off()
            finally:
                for s, h in old.items():
                    signal.signal(s, h)
                log.event(state.get("t", 0.0), f"exit {code}: {state['reason']}; motors off")
                if watchdog is not None:
                    watchdog.disarm()
    finally:
        for obj in reversed(opened):
            try:
                obj.close()
            except Exception:  # noqa: BLE001,S110
                pass
    print(f"neuroblimp teleop: {state['reason']}; {state['rows']} rows in {log_path}",
          file=sys.stderr)
    return code


def _ui(scr: Any, args: argparse.Namespace, cfg: Any, clock: Any, radar: Any, outputs: Any,
        mapping: Any, log: Any, world: Any, watchdog: Any, state: dict[str, Any]) -> None:
    curses.curs_set(0)
    scr.nodelay(True)
    scr.keypad(True)
    u_max = cfg.motors.u_max
    u = 0.0
    dt = args.dt
    t0 = clock.now()
    k = 0
    outputs.off()
    mapping.reset(1)
    beat = watchdog.beat if watchdog is not None else None
    while True:
        k += 1
        due = t0 + k * dt
        radar.poll_until(due, beat)
        now = clock.now()
        if now - due >= dt:                    # fell behind: skip, do not burst
            k += int((now - due) // dt)
        quit_ = False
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
        u = round(min(max(u, -u_max), u_max), 6)
        if quit_:
            outputs.off()
            return
        t = now - t0
        state["t"] = t
        alt, fresh = radar.altitude_now(now)
        cmd = mapping.command(u)
        outputs.apply(cmd)
        cells = [f"{t:.3f}", f"{cmd.u:.4f}", "" if alt is None or not fresh else f"{alt:.4f}",
                 str(int(fresh))]
        if world is not None:
            cells.append(f"{world.altitude:.4f}")
        state["started"] = state.get("started") or fresh     # rows from the first altitude on
        if state["started"]:
            log.raw_row(cells)
            state["rows"] += 1
        if beat is not None:
            watchdog.beat(force=True)
        _draw(scr, t, cmd, alt, fresh, log, state, world)


def _draw(scr: Any, t: float, cmd: Any, alt: float | None, fresh: bool, log: Any,
          state: dict[str, Any], world: Any) -> None:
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
    ]
    scr.erase()
    h, w = scr.getmaxyx()
    for i, line in enumerate(lines[: max(h - 1, 0)]):
        try:
            scr.addstr(i, 0, line[: max(w - 1, 0)])
        except curses.error:
            pass
    scr.refresh()

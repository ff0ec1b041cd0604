"""`neuroblimp fly`: assemble the loop from its parts (real or simulated) and run it.

On board: Position2Go adapter + pipeline + filter, the controller, gpiozero outputs (pigpio),
the watchdog process, the command port, the flight log, the monotonic clock. With `--sim`:
the same loop, with the simulated blimp and radar (`hardware.sim`), mock pins and by default a
virtual clock. Imports stay within numpy, pyserial and gpiozero (no scipy, no matplotlib).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from nbcore.errors import UserError
from snnir.paper import waypoints_text


def add_arguments(p: argparse.ArgumentParser) -> None:
    from hardware.controller import BACKEND_CHOICES

    p.add_argument("--controller", required=True, metavar="NET.json",
                   help="the network to fly (snnir JSON); its dt is the loop period")
    p.add_argument("--config", metavar="blimp.toml",
                   help="pins, limits, calibration, safety (default: the authors' wiring)")
    p.add_argument("--log", required=True, metavar="FILE",
                   help="flight log CSV to create (a folder: flight-<UTC time>.csv inside)")
    p.add_argument("--force", action="store_true", help="overwrite an existing log")
    p.add_argument("--duration", type=float, help="seconds (default: the whole schedule)")
    p.add_argument("--waypoints", default=waypoints_text(),
                   help=f"set-points in metres (default: the paper's {waypoints_text()})")
    p.add_argument("--hold", type=float, default=60.0, help="seconds per waypoint (60)")
    p.add_argument("--backend", default="auto", choices=BACKEND_CHOICES,
                   help="auto (default): on ARM c, cpu, reference, elsewhere cpu, c, reference, "
                   "the first that loads; c: the C99 kernel built with the system compiler at "
                   "first use; cpu: the Rust kernel; c and cpu fall back to reference (a warning "
                   "and an # event say why)")
    p.add_argument("--radar", metavar="PORT", help="radar serial port (default: radar.port)")
    p.add_argument("--outputs", default="gpio", metavar="gpio|record:PATH|none",
                   help="actuator backend: gpio (default), record:PATH (gpio on mock pins plus "
                   "a command record other processes can read), none")
    p.add_argument("--port", type=int, metavar="N",
                   help="command port on 127.0.0.1 (default loop.command_port; 0: any free; "
                   "-1: off; --sim default: any free)")
    p.add_argument("--no-watchdog", action="store_true",
                   help="no watchdog process (bench tests only: never in flight)")
    p.add_argument("--json", action="store_true", help="print the flight summary as JSON")
    g = p.add_argument_group("simulation (--sim)")
    g.add_argument("--sim", action="store_true",
                   help="hardware in the loop: simulated blimp and radar frames, mock pins")
    g.add_argument("--clock", choices=("virtual", "charged", "real"), default="virtual",
                   help="--sim clock: virtual (deterministic, fast), charged (virtual plus the "
                   "real compute time: deadline misses mean something), real (wall clock)")
    g.add_argument("--plant", metavar="plant.json",
                   help="the simulated blimp (default: the authors' 30 Hz model)")
    g.add_argument("--sim-h0", type=float, default=1.0, help="initial altitude, m (1.0)")
    g.add_argument("--sim-snr", type=float, default=10.0, help="floor SNR per sample, dB (10)")
    g.add_argument("--sim-scene", choices=("random", "fixed"), default="random",
                   help="random: gondola clutter, a second tone and floor reflectivity drawn "
                   "from --seed (radar.simulate.random_scene); fixed: the first release's "
                   "scene (8 cm at 0 dB)")
    g.add_argument("--sim-calibration", action="store_true",
                   help="give the pipeline a calibration of the simulated sensor (default: "
                   "none, the radar.background of the config, self by default)")
    g.add_argument("--sim-faults", default="", metavar="KIND:T0-T1,...",
                   help="radar faults in time windows: drop (silence), noise (no floor), "
                   "spike (wrong range), e.g. drop:20-24")
    g.add_argument("--sim-fault-rate", type=float, default=0.0,
                   help="random fault bursts per radar frame (0)")
    g.add_argument("--seed", type=int, default=0, help="simulation seed (0)")
    from hardware.live.station import add_arguments as add_live_arguments

    add_live_arguments(p)


def _checked(args: argparse.Namespace, cfg: Any) -> tuple[Any, Any, float]:
    """The network, schedule and duration the arguments name, refused in one line where they
    do not fit this runtime or the safety envelope."""
    import snnir
    from blimp.sim import parse_waypoints
    from hardware.loop import Schedule

    net = snnir.load(args.controller)
    if not 0.01 <= net.dt <= 5.0:
        raise UserError(f"the network's dt ({net.dt:g} s) is not a loop period this runtime "
                        "supports (0.01..5 s)")
    waypoints = parse_waypoints(args.waypoints)
    if not args.hold > 0:
        raise UserError(f"--hold must be > 0, got {args.hold}")
    lo, hi = cfg.safety.envelope
    for w in waypoints:
        if not lo <= w <= hi:
            raise UserError(f"waypoint {w:g} m outside the safety envelope {lo:g}..{hi:g} m")
    schedule = Schedule(waypoints, args.hold)
    duration = schedule.duration if args.duration is None else args.duration
    if not duration > 0 or not math.isfinite(duration):
        raise UserError(f"--duration must be > 0, got {args.duration}")
    if args.sim_fault_rate < 0 or args.sim_fault_rate >= 1:
        raise UserError(f"--sim-fault-rate must be in [0, 1), got {args.sim_fault_rate}")
    port_arg = getattr(args, "port", None)
    if port_arg is not None and not -1 <= port_arg <= 65535:
        raise UserError(f"--port must be -1 (off), 0 (any free port) or 1..65535, got "
                        f"{port_arg}")
    if not (args.outputs in ("gpio", "none") or args.outputs.startswith("record:")):
        raise UserError(f"--outputs must be gpio, record:PATH or none, got {args.outputs!r}")
    return net, schedule, duration


def _open_radar(args: argparse.Namespace, cfg: Any, clock: Any,
                outputs: Any) -> tuple[Any, Any, Any]:
    """(radar input, world, outputs): the device, or under --sim the simulated blimp, its
    radar and scene (the outputs then also drive the simulated actuators)."""
    from hardware.radar_input import RadarInput, build_pipeline, open_device

    world = None
    if args.sim:
        from blimp.model import load_plant
        from hardware.sim import FaultPlan, SimOutputs, SimRadar, SimWorld, parse_faults
        from radar.simulate import Scene, random_scene

        plant = load_plant(args.plant) if args.plant else None
        world = SimWorld(clock, h0=args.sim_h0, plant=plant, actuator=cfg.actuator_config())
        faults = FaultPlan(parse_faults(args.sim_faults), args.sim_fault_rate, args.seed)
        scene = random_scene(args.seed, snr_db=args.sim_snr) \
            if args.sim_scene == "random" else Scene(snr_db=args.sim_snr)
        source = SimRadar(world, clock, scene=scene, seed=args.seed, faults=faults)
        pipeline, flt = build_pipeline(
            cfg, source.params, source.background() if args.sim_calibration else None)
        outputs = SimOutputs(outputs, world)
    else:
        source = open_device(cfg, args.radar)
        pipeline, flt = build_pipeline(cfg, source.params)
    return (RadarInput(source, pipeline, flt, clock, stale_timeout=cfg.safety.stale_timeout),
            world, outputs)


def _flight_meta(args: argparse.Namespace, cfg: Any, net: Any, backend: str,
                 schedule: Any, duration: float) -> dict[str, Any]:
    """The flight log's `# meta` (FORMATS.md)."""
    meta = {"controller": str(args.controller), "kind": net.kind, "backend": backend,
            "sim": bool(args.sim), "clock": args.clock if args.sim else "monotonic",
            "config": cfg.source, "waypoints": list(schedule.waypoints), "hold_s": args.hold,
            "duration_s": duration}
    if args.sim:
        meta.update(seed=args.seed, sim_h0=args.sim_h0, sim_faults=args.sim_faults,
                    sim_scene=args.sim_scene, sim_calibration=bool(args.sim_calibration),
                    sim_fault_rate=args.sim_fault_rate)
    return meta


def _arm_watchdog(args: argparse.Namespace, cfg: Any, net: Any, sched: Any, log: Any,
                  log_path: Any) -> Any:
    """The watchdog process (None when off), its settings written to the log."""
    from hardware.watchdog import Watchdog, timeout_for, watchdog_outputs, worst_case

    if not cfg.watchdog.enabled or args.no_watchdog:
        return None
    wd_timeout = timeout_for(cfg, net.dt)
    wd_spec = watchdog_outputs(cfg, args.outputs, args.sim)
    if wd_spec == "none" and not args.sim:
        log.event(0.0, f"warning: pin factory {cfg.pins.factory!r}: the watchdog can kill a "
                  "frozen loop but cannot zero the outputs (use pigpio)")
    watchdog = Watchdog(outputs=wd_spec, timeout=wd_timeout, config=args.config,
                        log=str(log_path), start_timeout=cfg.watchdog.start_timeout,
                        rt_priority=sched.watchdog_rt_priority())
    how = "set in the config" if cfg.watchdog.timeout is not None else \
        f"derived from dt {net.dt:g} s"
    log.event(0.0, f"watchdog pid {watchdog.pid}, timeout {wd_timeout:g} s ({how}; "
              f"{worst_case(wd_timeout)}), outputs {wd_spec}")
    return watchdog


def _report(args: argparse.Namespace, result: Any, log_path: Any) -> None:
    """The run's summary: one JSON document, or two lines on stderr."""
    from hardware.loop import EXIT_DIVERGED

    if args.json:
        from nbcore.console import print_json

        print_json({"log": str(log_path), **result.summary})
        return
    s = result.summary
    print(f"neuroblimp: {result.reason} (exit {result.exit_code}); {s.get('ticks', 0)} "
          f"ticks, {s.get('deadline_misses', 0)} deadline misses, log {log_path}",
          file=sys.stderr)
    if s.get("rmsae_m") is not None and result.exit_code != EXIT_DIVERGED:   # one line
        print(f"neuroblimp: RMSAE {s['rmsae_m']:.3f} m, {100 * s['time_in_band']:.1f} % of "
              f"ticks within +-{s['band_m']:g} m of h_ref ({s['tracking_altitude']})",
              file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from hardware.realtime import single_threaded_math

    math_note = single_threaded_math()             # before numpy's import (hardware/realtime)
    from hardware.clock import MonotonicClock, VirtualClock
    from hardware.command import CommandPort
    from hardware.config import load_config
    from hardware.controller import make_controller
    from hardware.flightlog import FlightLog, default_log_path
    from hardware.live.station import open_live
    from hardware.loop import FlightLoop
    from hardware.outputs import open_outputs
    from hardware.realtime import current, raise_priority
    from hardware.watchdog import sd_notify
    from nbcore.outputs import claim

    cfg = load_config(args.config)
    if args.sim:
        cfg = cfg.with_("pins", factory="mock")
    net, schedule, duration = _checked(args, cfg)
    controller, backend, note = make_controller(net, args.backend)
    if note:
        print(f"neuroblimp: warning: {note}", file=sys.stderr)
    log_path = default_log_path(args.log)
    # the log is not an input, a folder or a special file (its own exists-rule is below)
    claim([log_path], force=True, inputs=[args.controller, args.config, args.plant])
    if log_path.exists() and not args.force:
        raise UserError("flight log exists; logs are append-only, choose a new name or --force",
                        where=str(log_path))

    realtime = not args.sim or args.clock == "real"
    # a virtual-clock simulation computes flat out: never at real-time priority
    sched = raise_priority(cfg.loop.nice, cfg.loop.rt_priority) if realtime else current()
    opened: list[Any] = []          # closed in reverse order whatever happens
    try:
        clock: Any = MonotonicClock()
        if args.sim and args.clock != "real":
            clock = VirtualClock(charge_compute=args.clock == "charged")
        outputs = open_outputs(cfg, args.outputs)
        opened.append(outputs)
        radar, world, outputs = _open_radar(args, cfg, clock, outputs)
        opened.append(radar)

        port_no = args.port if args.port is not None else (0 if args.sim else
                                                            cfg.loop.command_port)
        port = CommandPort(port_no) if port_no >= 0 else None
        if port is not None:
            opened.append(port)

        meta = _flight_meta(args, cfg, net, backend, schedule, duration)
        log = FlightLog(log_path, meta=meta, fsync_interval=cfg.loop.fsync_interval,
                        overwrite=args.force)
        opened.append(log)
        for text in (note, math_note):
            if text:
                log.event(0.0, text)
        log.event(0.0, f"scheduling: {sched.describe()}")
        if port is not None:
            log.event(0.0, f"command port {port.host}:{port.port}")
            print(f"neuroblimp: command port {port.host}:{port.port}", file=sys.stderr)

        # before the watchdog: a busy --live port must end the run before anything is armed
        live = open_live(args, net=net, radar=radar, log=log, port=port,
                         meta={**meta, "envelope": list(cfg.safety.envelope), "dt": net.dt})
        opened.append(live)
        watchdog = _arm_watchdog(args, cfg, net, sched, log, log_path)
        loop = FlightLoop(cfg=cfg, controller=controller, dt=net.dt, clock=clock, radar=radar,
                          outputs=outputs, log=live.log, schedule=schedule, duration=duration,
                          world=world, port=live.port, watchdog=watchdog,
                          meta={"backend": backend}, notify=sd_notify,
                          telemetry=live.telemetry)
        opened.remove(log)
        if port is not None:
            opened.remove(port)
        opened.remove(radar)
        result = loop.run()
    finally:
        for obj in reversed(opened):
            try:
                obj.close()
            except Exception:  # noqa: BLE001,S110 - the cause is already on its way
                pass
        sched.restore()
    _report(args, result, log_path)
    return result.exit_code


def motors_off(args: argparse.Namespace) -> int:
    """`neuroblimp motors-off`: zero the motor outputs and put the servo to neutral, through
    pigpiod when the factory is pigpio (the systemd unit's ExecStopPost), else through gpiozero
    in this process."""
    from hardware.config import load_config
    from hardware.outputs import GpioOutputs, zero_pigpio

    cfg = load_config(args.config)
    if args.factory:
        cfg = cfg.with_("pins", factory=args.factory)
    if cfg.pins.factory == "pigpio":
        try:
            zero_pigpio(cfg)
        except ImportError:
            raise UserError("the pigpio module is missing (sudo apt install python3-pigpio)") \
                from None
    else:
        out = GpioOutputs(cfg)
        out.close()
    if not args.quiet:
        print(f"motors off (GPIO {cfg.pins.motor1_pwm}, {cfg.pins.motor2_pwm}), servo neutral "
              f"({cfg.servo.neutral_deg:g} deg, GPIO {cfg.pins.servo})")
    return 0

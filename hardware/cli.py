"""Commands of the `hardware` package: fly, teleop, log plot, log compare, motors-off."""

from __future__ import annotations

import argparse

from nbcore.outputs import add_force


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's commands to the `neuroblimp` parser."""
    from hardware import fly

    p = sub.add_parser(
        "fly", help="fly a controller on board (or --sim: hardware in the loop)",
        description="The on-board loop at the network's rate (5 Hz): radar -> filter -> "
        "controller -> actuator mapping -> motors and servo, with the safety supervisor, the "
        "watchdog process, the command port on 127.0.0.1 and an append-only flight log. "
        "Exit codes: 0 done/landed, 2 bad input, 4 stopped by command, 5 radar lost, "
        "6 watchdog lost, 7 simulation diverged (--sim), 70 internal error, 128+N signal N "
        "(130 SIGINT, 143 SIGTERM).")
    fly.add_arguments(p)
    p.set_defaults(func=fly.run)

    p = sub.add_parser(
        "teleop", help="keyboard control of the motors over SSH (curses), logging for identify",
        description="Drive u with the keyboard (Up/Down or k/j: +-0.1 V, PgUp/PgDn: +-0.5 V, "
        "space or 0: zero, q: quit) at the loop rate, showing the radar altitude; logs "
        "t,u,altitude,valid (the format `neuroblimp identify` reads). With --sim the blimp "
        "and radar are simulated; --sim --script replays commands without a terminal.")
    _teleop_args(p)
    p.set_defaults(func=_cmd_teleop)

    p = sub.add_parser("log", help="flight logs: plot, errors for infer, compare with mocap",
                       description="Work with flight logs written by `neuroblimp fly`.")
    ls = p.add_subparsers(dest="log_command", metavar="SUBCOMMAND", required=True)
    q = ls.add_parser("plot", help="the paper's Fig. 6 from a flight log",
                      description="Altitude (radar, and true in simulation) against the "
                      "set-point over time, with the motor command below.")
    q.add_argument("log", metavar="FLIGHT.csv")
    q.add_argument("-o", "--output", required=True, metavar="PNG")
    add_force(q, "output")
    q.add_argument("--mocap", metavar="OPTITRACK.csv", help="add motion-capture height")
    q.add_argument("--axis", default="y", choices=("x", "y", "z"),
                   help="up axis of the OptiTrack export (Motive default: y)")
    q.add_argument("--offset", type=float, default=0.0,
                   help="seconds added to the mocap time to align it with the flight log")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_cmd_log_plot)
    q = ls.add_parser("errors", help="the controller's errors of a flight, for `infer`",
                      description="Write errors.csv (t, error, u_flight) from a flight log: "
                      "error = h_ref - altitude, the input the loop gave the controller, at "
                      "every tick the controller drove (safety mode fly, valid altitude; the "
                      "other ticks are the safety supervisor's, and skipped); u_flight is the "
                      "u the loop applied. `neuroblimp infer NET --errors errors.csv` replays "
                      "them as consecutive steps, without the controller resets of a resumed "
                      "flight (FORMATS.md).")
    q.add_argument("log", metavar="FLIGHT.csv")
    q.add_argument("-o", "--output", required=True, metavar="errors.csv")
    q.add_argument("--source", choices=("radar", "true"), default="radar",
                   help="altitude of the error: radar (what the controller saw, default) or "
                   "true (simulated flights)")
    q.add_argument("--force", action="store_true", help="replace an existing output")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_cmd_log_errors)
    q = ls.add_parser("compare", help="radar altitude vs motion-capture height (RMSE)",
                      description="Import an OptiTrack CSV export (time and height: a Motive "
                      "export, or a plain CSV with columns time,height) beside a flight log "
                      "and report the RMSE of the radar altitude against it.")
    q.add_argument("log", metavar="FLIGHT.csv")
    q.add_argument("mocap", metavar="OPTITRACK.csv")
    q.add_argument("--axis", default="y", choices=("x", "y", "z"),
                   help="up axis of a Motive export (default y)")
    q.add_argument("--body", help="rigid body name in a Motive export (default: the first)")
    q.add_argument("--offset", type=float, default=None,
                   help="seconds added to the mocap time (default: --align)")
    q.add_argument("--max-offset", type=float, default=30.0,
                   help="search range of the automatic time alignment, s (30)")
    q.add_argument("--height-offset", type=float, default=0.0,
                   help="metres added to the mocap height (marker above the radar)")
    q.add_argument("-o", "--output", metavar="CSV", help="write the aligned samples ('-': "
                   "stdout)")
    add_force(q, "output")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_cmd_log_compare)
    q = ls.add_parser("replay", help="serve a recorded flight on the ground-station page",
                      description="Play a flight log back through the ground station (the "
                      "page and /telemetry of `fly --live`), at the recorded pace times "
                      "--speed; read-only. Without --linger it serves until Ctrl-C once the "
                      "log is over.")
    q.add_argument("log", metavar="FLIGHT.csv")
    from hardware.live.station import add_arguments as add_live_arguments

    add_live_arguments(q, required=True)
    q.add_argument("--speed", type=float, default=1.0,
                   help="playback speed, times the recorded pace (1)")
    q.add_argument("--linger", type=float, default=None, metavar="S",
                   help="seconds to keep serving after the end (default: until Ctrl-C)")
    q.add_argument("--json", action="store_true", help="print what was replayed as JSON")
    q.set_defaults(func=_cmd_log_replay)

    p = sub.add_parser("motors-off", help="zero the motors and centre the servo (ExecStopPost)",
                       description="Set both motor PWMs to zero and the servo to neutral; "
                       "through pigpiod with the pigpio factory (works after the loop died).")
    p.add_argument("--config", metavar="blimp.toml")
    p.add_argument("--factory", choices=("pigpio", "lgpio", "rpigpio", "native", "mock"))
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=fly.motors_off)


def _teleop_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="blimp.toml")
    p.add_argument("--log", required=True, metavar="FILE", help="CSV to create: t,u,altitude,valid")
    p.add_argument("--force", action="store_true", help="overwrite an existing log")
    p.add_argument("--dt", type=float, default=0.2, help="loop period, s (0.2)")
    p.add_argument("--step", type=float, default=0.1, help="u change per key, V (0.1)")
    p.add_argument("--radar", metavar="PORT")
    p.add_argument("--outputs", default="gpio", metavar="gpio|record:PATH|none")
    p.add_argument("--no-watchdog", action="store_true")
    p.add_argument("--duration", type=float, metavar="S",
                   help="end after S seconds (default: q; with --script, 10 s after its end)")
    p.add_argument("--sim", action="store_true", help="simulated blimp and radar, mock pins")
    p.add_argument("--script", metavar="T:U,...",
                   help="with --sim: commands instead of the keyboard (u = U volts from T "
                   "seconds on), on the virtual clock, no terminal needed")
    p.add_argument("--sim-h0", type=float, default=1.0, help="initial altitude, m (1.0)")
    p.add_argument("--seed", type=int, default=0)
    from hardware.live.station import add_arguments as add_live_arguments

    add_live_arguments(p)


def _cmd_teleop(args: argparse.Namespace) -> int:
    from hardware.teleop import run

    return run(args)


def _cmd_log_plot(args: argparse.Namespace) -> int:
    from hardware.analysis import cmd_plot

    return cmd_plot(args)


def _cmd_log_replay(args: argparse.Namespace) -> int:
    from hardware.live.replay import run

    return run(args)
def _cmd_log_errors(args: argparse.Namespace) -> int:
    from hardware.analysis import cmd_errors

    return cmd_errors(args)


def _cmd_log_compare(args: argparse.Namespace) -> int:
    from hardware.analysis import cmd_compare

    return cmd_compare(args)

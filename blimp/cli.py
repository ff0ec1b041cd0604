"""Commands of the `blimp` package: `neuroblimp identify` and `neuroblimp simulate`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from nbcore.errors import UserError
from nbcore.fileio import finite


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's commands to the `neuroblimp` parser."""
    p = sub.add_parser(
        "identify", help="identify the blimp's altitude model from a teleoperation log",
        description="Fit the paper's double integrator (n1, n2) and the full second-order "
        "model (d1, d2, n1, n2) with the operating altitude to a log with columns t, u and "
        "h (or altitude), by minimizing the simulated-output NRMSAE; errors on a held-out "
        "tail. See FORMATS.md, 'Logs for neuroblimp identify'.")
    p.add_argument("log", help="CSV log: t [s], u [V], h or altitude [m]")
    p.add_argument("-o", "--output", help="plant.json to write")
    p.add_argument("--structure", choices=["full", "paper"], default="full",
                   help="which fit goes into plant.json (default full)")
    p.add_argument("--dt", default="0.2",
                   help="time step of the written plant [s], converted through the continuous "
                   "model when it differs from the log's; 'log' keeps the log's (default 0.2, "
                   "the 5 Hz loop)")
    p.add_argument("--holdout", type=float, default=0.2,
                   help="fraction of the log at its end kept out of the fit (default 0.2)")
    p.add_argument("--unit", choices=["V", "speed"], default="V",
                   help="unit of the u column (default V)")
    p.add_argument("--no-resample", action="store_true",
                   help="refuse unevenly sampled logs instead of resampling them")
    p.add_argument("--png", help="write a figure like the paper's Fig. 5")
    p.add_argument("--json", action="store_true", help="print the fit as JSON")
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser(
        "simulate", help="fly a network in closed loop against the blimp model",
        description="Closed-loop simulation (SPEC's episode) of a network against a plant: "
        "the paper's waypoints by default, or the training schedule; writes trajectory.csv, "
        "metrics.json and simulate.png into the output folder.")
    p.add_argument("network", help="network file (snnir JSON)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--plant", help="plant.json (default: the authors' model at 5 Hz in volts)")
    p.add_argument("--waypoints", default="3,2,1,2.5,1.5",
                   help="comma-separated altitudes [m] (default 3,2,1,2.5,1.5)")
    p.add_argument("--hold", type=float, default=60.0,
                   help="seconds each waypoint is held (default 60)")
    p.add_argument("--training", action="store_true",
                   help="use the training schedule instead: --setpoints random set-points in "
                   "[0, 3] m of --setpoint-hold s, drawn with --seed")
    p.add_argument("--setpoints", type=int, default=10)
    p.add_argument("--setpoint-hold", type=float, default=15.0)
    p.add_argument("--noise", type=float, default=0.1,
                   help="std of the Gaussian radar noise [m] (default 0.1)")
    p.add_argument("--seed", type=int, default=0, help="noise (and schedule) seed")
    p.add_argument("--backend", default="reference",
                   help="executor from backends.BACKENDS (default reference; e.g. cpu)")
    p.add_argument("--delay", type=float, default=0.0,
                   help="radar delay [s], rounded to whole control steps")
    p.add_argument("--dropout", type=float, default=0.0,
                   help="probability that a step has no new radar reading (held)")
    p.add_argument("--outliers", type=float, default=0.0,
                   help="probability of an outlier reading, uniform in 0-4 m")
    p.add_argument("--actuator", action="store_true",
                   help="add the actuator model: dead zone, servo hysteresis and flip time")
    p.add_argument("--duty-levels", type=int, default=None,
                   help="with --actuator: PWM duty resolution (default continuous)")
    p.add_argument("--servo-flip", type=float, default=0.3,
                   help="with --actuator: servo time for 180 degrees [s] (default 0.3)")
    p.add_argument("--hysteresis", type=float, default=0.3,
                   help="with --actuator: servo switching band around u = 0 [V] (default 0.3)")
    p.add_argument("--no-png", action="store_true", help="skip the figure")
    p.add_argument("--json", action="store_true", help="print metrics.json on stdout")
    p.set_defaults(func=cmd_simulate)


# ---------------------------------------------------------------------------- identify


def cmd_identify(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from blimp import sysid
    from nbcore.console import print_json

    log = sysid.read_log(args.log, resample=not args.no_resample)
    for note in log.notes:
        print(f"neuroblimp: warning: {args.log}: {note}", file=sys.stderr)
    fits = sysid.identify(log, holdout=args.holdout, unit=args.unit)
    n_fit = int(round(log.t.size * (1.0 - args.holdout)))
    chosen = fits["full" if args.structure == "full" else "paper"]
    if args.structure == "full":
        chosen.plant.check_stable("identified full model")
    dt_out = _parse_dt(args.dt, log.dt)
    if dt_out is None:
        plant = chosen.plant
    elif abs(dt_out - log.dt) <= 1e-6 * dt_out:
        # the log's step is the target up to clock rounding (0.19999999999998863): take the
        # exact target so that networks of that dt match the plant
        plant = replace(chosen.plant, dt=dt_out)
    else:
        plant = chosen.plant.resample(dt_out)
    errors = {k: v for k, v in chosen.errors.items() if v == v}     # no NaN in JSON
    plant = replace(plant, name=f"identified-{chosen.structure}",
                    meta={"log": str(args.log), "log_dt": log.dt, "samples": int(log.t.size),
                          "holdout": args.holdout, **errors})
    result: dict[str, Any] = {
        "log": {"path": str(args.log), "samples": int(log.t.size), "dt": log.dt,
                "duration_s": float(log.t[-1] - log.t[0]), "altitude_column":
                log.altitude_column, "resampled": log.resampled, "fit_samples": n_fit,
                "holdout_samples": int(log.t.size - n_fit)},
        "notes": log.notes,
        "paper": fits["paper"].summary(),
        "full": fits["full"].summary(),
        "structure": chosen.structure,
        "plant": plant.to_dict(provenance={}),
    }
    result["plant"].pop("provenance", None)
    if args.output:
        plant.save(args.output)
    if args.png:
        sysid.figure(log, fits, n_fit, args.png)
    if args.json:
        print_json(finite(result))
    else:
        for name in ("paper", "full"):
            s = result[name]
            print(f"{name:5s}: d1 {s['d1']:.6f} d2 {s['d2']:.6f} n1 {s['n1']:.6g} "
                  f"n2 {s['n2']:.6g} op {s['operating_point']:.3f} m  RMSAE fit "
                  f"{s['rmsae_fit']:.3f} m, held-out {s['rmsae_holdout']:.3f} m "
                  f"(NRMSAE {s['nrmsae_holdout']:.3f})")
        if args.output:
            print(f"wrote {args.output} ({chosen.structure}, dt {plant.dt:g} s)")
    return 0


def _parse_dt(text: str, log_dt: float) -> float | None:
    if text == "log":
        return None
    try:
        dt = float(text)
    except ValueError:
        raise UserError(f"--dt must be seconds or 'log', got {text!r}") from None
    if not dt > 0:
        raise UserError(f"--dt must be > 0, got {dt}")
    return dt


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    import snnir
    from blimp import metrics as M
    from blimp.actuator import ActuatorConfig
    from blimp.model import load_plant
    from blimp.sensor import SensorConfig
    from blimp.sim import (
        check_dt,
        compile_network,
        parse_waypoints,
        simulate,
        training_schedule,
        waypoint_schedule,
    )
    from nbcore.console import print_json
    from nbcore.fileio import write_csv, write_json
    from nbcore.provenance import provenance

    net = snnir.load(args.network)
    plant = load_plant(args.plant)
    check_dt(net, plant, where=args.network)
    dt = plant.dt
    if args.training:
        if args.setpoints < 1:
            raise UserError(f"--setpoints must be >= 1, got {args.setpoints}")
        if round(args.setpoint_hold / dt) < 1:
            raise UserError(f"--setpoint-hold must be at least one step ({dt:g} s)")
        refs = training_schedule(args.seed, dt=dt, n_setpoints=args.setpoints,
                                 hold_s=args.setpoint_hold)
        schedule: dict[str, Any] = {"kind": "training", "setpoints": args.setpoints,
                                    "hold_s": args.setpoint_hold}
    else:
        wp = parse_waypoints(args.waypoints)
        refs = waypoint_schedule(wp, args.hold, dt)
        schedule = {"kind": "waypoints", "waypoints": list(wp), "hold_s": args.hold}
    if not (args.noise >= 0 and np.isfinite(args.noise)):
        raise UserError(f"--noise must be >= 0, got {args.noise}")
    if args.delay < 0:
        raise UserError(f"--delay must be >= 0, got {args.delay}")
    sensor = SensorConfig(noise_std=args.noise, delay_steps=int(round(args.delay / dt)),
                          dropout_p=args.dropout, outlier_p=args.outliers)
    actuator = (ActuatorConfig(duty_levels=args.duty_levels, servo_flip_s=args.servo_flip,
                               hysteresis=args.hysteresis) if args.actuator else None)
    ctrl = compile_network(net, args.backend)
    res = simulate(ctrl, plant, refs, seed=args.seed, sensor=sensor, actuator=actuator)
    t = np.arange(refs.shape[1]) * dt
    h_ref, h, alt, u = res["h_ref"][0], res["h"][0], res["altitude"][0], res["u"][0]
    metrics = M.compute(h_ref, h, u, dt)
    out = Path(args.output)
    header = ["t", "h_ref", "h_true", "altitude", "u"]
    cols = [t, h_ref, h, alt, u]
    if actuator is not None:
        header.append("u_applied")
        cols.append(res["u_applied"][0])
        metrics["control_effort_applied"] = M.control_effort(res["u_applied"][0], dt)
    write_csv(out / "trajectory.csv", header, zip(*(c.tolist() for c in cols)), seed=args.seed)
    doc = {
        **metrics,
        "network": str(args.network), "kind": net.kind, "backend": args.backend,
        "plant": plant.to_dict(provenance={}),
        "schedule": schedule,
        "sensor": {"noise_std": sensor.noise_std, "delay_steps": sensor.delay_steps,
                   "dropout_p": sensor.dropout_p, "outlier_p": sensor.outlier_p},
        "actuator": None if actuator is None else {
            "dead_zone": actuator.dead_zone, "hysteresis": actuator.hysteresis,
            "duty_levels": actuator.duty_levels, "servo_flip_s": actuator.servo_flip_s},
        "provenance": provenance(seed=args.seed),
    }
    doc["plant"].pop("provenance", None)
    write_json(out / "metrics.json", doc)
    if not args.no_png:
        _figure(t, h_ref, h, alt, u, metrics, net.kind, out / "simulate.png")
    if args.json:
        print_json(doc)
    else:
        print(f"RMSAE {metrics['rmsae']:.3f} m, time in band {100 * metrics['time_in_band']:.1f}"
              f" %, effort {metrics['control_effort']:.1f} V s -> {out}")
    return 0


def _figure(t: Any, h_ref: Any, h: Any, alt: Any, u: Any, metrics: dict[str, Any], kind: str,
            path: Path) -> None:
    """Like the paper's Fig. 6: altitude and reference on top, motor commands below."""
    from nbcore.errors import require

    require("matplotlib", "sim")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nbcore.fileio import savefig

    fig, (ax, bx) = plt.subplots(2, 1, sharex=True, figsize=(8, 5),
                                 gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(t, alt, color="0.7", lw=0.6, label="radar (simulated)")
    ax.plot(t, h, color="tab:blue", lw=1.2, label=r"$h$")
    ax.step(t, h_ref, where="post", color="k", ls="--", lw=1, label=r"$h_{ref}$")
    ax.set_ylabel("altitude [m]")
    ax.set_title(f"{kind.upper()}: RMSAE {metrics['rmsae']:.3f} m", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    bx.step(t, u, where="post", color="tab:purple", lw=0.8)
    bx.set_ylabel("u [V]")
    bx.set_xlabel("time [s]")
    fig.tight_layout()
    savefig(fig, path, dpi=120)
    plt.close(fig)

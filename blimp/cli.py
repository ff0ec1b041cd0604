"""Commands of the `blimp` package: `neuroblimp identify`."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from nbcore.errors import UserError
from nbcore.fileio import finite
from nbcore.outputs import add_force


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's commands to the `neuroblimp` parser."""
    p = sub.add_parser(
        "identify", help="identify the blimp's altitude model from a teleop or flight log",
        description="Fit the paper's double integrator (n1, n2) and the full second-order "
        "model (d1, d2, n1, n2) with the operating altitude to a log with columns t, u and "
        "h (or altitude), by minimizing the simulated-output NRMSAE; errors on a held-out "
        "tail. Reads `teleop` and `fly` logs: rows without a valid altitude are skipped and "
        "the log is split at the gaps. See FORMATS.md, 'Logs for neuroblimp identify'.")
    p.add_argument("log", help="CSV log: t [s], u [V], h or altitude [m] (optional valid 0/1)")
    p.add_argument("-o", "--output", help="plant.json to write ('-': stdout)")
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
    add_force(p, "outputs")
    p.add_argument("--json", action="store_true", help="print the fit as JSON")
    p.set_defaults(func=cmd_identify)


# ---------------------------------------------------------------------------- identify


def cmd_identify(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from blimp import sysid
    from nbcore.console import print_json
    from nbcore.outputs import claim, is_stdout

    to_stdout = is_stdout(args.output)
    if to_stdout and args.json:
        raise UserError("-o - and --json both write on stdout: choose one")
    if is_stdout(args.png):
        raise UserError("--png -: a figure cannot go to stdout; give a file name")
    claim([args.output, args.png], force=args.force, inputs=[args.log], stdout=True)
    log = sysid.read_log(args.log, resample=not args.no_resample)
    for note in log.notes:
        print(f"neuroblimp: warning: {args.log}: {note}", file=sys.stderr)
    fits = sysid.identify(log, holdout=args.holdout, unit=args.unit)
    n_fit = int(log.fit_mask(args.holdout).sum())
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
                "holdout_samples": int(log.t.size - n_fit), "skipped_rows": log.skipped_rows,
                "segments": [{"start_s": float(log.t[a]), "end_s": float(log.t[b - 1]),
                              "samples": b - a} for a, b in log.segments]},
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
        sysid.figure(log, fits, args.holdout, args.png)
    if args.json:
        print_json(finite(result))
    else:
        print_fit = print if not to_stdout else _stderr
        for name in ("paper", "full"):
            s = result[name]
            print_fit(f"{name:5s}: d1 {s['d1']:.6f} d2 {s['d2']:.6f} n1 {s['n1']:.6g} "
                  f"n2 {s['n2']:.6g} op {s['operating_point']:.3f} m  RMSAE fit "
                  f"{s['rmsae_fit']:.3f} m, held-out {s['rmsae_holdout']:.3f} m "
                  f"(NRMSAE {s['nrmsae_holdout']:.3f})")
        if args.output and not to_stdout:
            print(f"wrote {args.output} ({chosen.structure}, dt {plant.dt:g} s)")
    return 0


def _stderr(text: str) -> None:
    print(text, file=sys.stderr)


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

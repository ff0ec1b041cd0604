"""`neuroblimp infer`, `compile` and `simulate`: a network on an executor or as a target.

Every name comes from `backends.registry`; `simulate` flies the network in closed loop
against the blimp model (`blimp.sim`), on any executor.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nbcore.errors import UserError
from nbcore.outputs import add_force

#: Bytes `simulate` holds per control step at its peak: the (R, T) arrays, the trajectory's
#: Python rows and CSV text, the figure (generous: see nbcore.resources).
SIMULATE_BYTES_PER_STEP = 1024
#: ... and per step of radar delay (the reading history).
DELAY_BYTES_PER_STEP = 32


@dataclass(frozen=True)
class TargetOption:
    """An option of `neuroblimp compile` that only some targets take: the flag, the keyword of
    the target's `write_target` (what its registry entry lists in `accepts`), argparse's
    keywords and the group it is listed under in --help."""

    flag: str
    keyword: str
    group: str
    argparse: dict[str, Any] = field(default_factory=dict)

    @property
    def dest(self) -> str:
        return self.flag.lstrip("-").replace("-", "_")


_NIR = "target nir (snnir/SPEC.md section 11; docs/NIR_PEERS.md)"
_LAVA = "target lava"

#: Every target option; a target lists the keywords it accepts in its registry entry, and an
#: option given for a target that does not accept it is refused in one line.
TARGET_OPTIONS: tuple[TargetOption, ...] = (
    TargetOption("--plant", "plant", _LAVA, {
        "metavar": "PLANT.json", "help": "the plant whose closed loop the resource report "
        "measures spikes per step on (default: the built-in model)"}),
    TargetOption("--nir-dt", "nir_dt", _NIR, {
        "type": float, "metavar": "DT", "help": "graph step [s] the time constants are written "
        "for, recorded as metadata dt (default: the network's dt; snnTorch 1.0 needs 1e-4)"}),
    TargetOption("--nir-r", "nir_r", _NIR, {
        "choices": ("1", "tau/dt"), "help": "1 (default): the Euler input gain in the weights "
        "(Norse ignores r); tau/dt: gain 1 (snnTorch needs r dt/tau equal across a layer)"}),
    TargetOption("--nir-decay-one", "decay_one", _NIR, {
        "choices": ("finite", "split"), "help": "a decay of exactly 1: finite (default; tau = "
        "dt * 2^60 in one LIF/LI) or split (IF/I nodes, one branch per decay class)"}),
    TargetOption("--normalize-thresholds", "normalize_thresholds", _NIR, {
        "action": "store_true", "help": "weights W_i / theta_i and threshold 1 (for one "
        "threshold per layer)"}),
    TargetOption("--nir-core", "core", _NIR, {
        "action": "store_true", "help": "write the spiking core only: Input(N) -> Linear -> "
        "LIF -> Output(H), the hidden spikes (for peers without LI)"}),
    TargetOption("--with-encoder", "with_encoder", _NIR, {
        "action": "store_true", "help": "the full version-1 graph from the error e (Threshold "
        "encoder, Scale)"}),
    TargetOption("--ann-affine-metadata", "ann_affine_metadata", _NIR, {
        "action": "store_true", "help": "write an ANN anyway: Affine layers with the tanh in "
        "node metadata (NIR has no tanh node)"}),
)


def register(sub: argparse._SubParsersAction) -> None:
    from backends import registry
    from snnir.paper import waypoints_text
    executors = registry.names(registry.EXECUTOR)

    p = sub.add_parser("infer", help="open-loop inference over a CSV of errors",
                       description="Run a network over the `error` column of a CSV and write "
                       "step,error,u (an SNN adds `spikes`, the step's hidden spikes as a 0/1 "
                       "string).")
    p.add_argument("network", help="network file (snnir or snnir-fixed JSON)")
    p.add_argument("--errors", required=True, help="CSV with an `error` column")
    p.add_argument("--backend", default="reference", choices=executors,
                   help="executor (default: reference, the numpy oracle)")
    p.add_argument("-o", "--output", required=True, help="CSV to write ('-': stdout)")
    add_force(p, "output")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=cmd_infer)

    p = sub.add_parser("compile", help="compile a network for a target (lava, nir, c)",
                       description="Compile a network into an artefact for another toolchain.")
    p.add_argument("network", help="network file (snnir JSON)")
    p.add_argument("--target", required=True, choices=registry.names(registry.TARGET))
    p.add_argument("-o", "--output", required=True, help="file or folder to write")
    add_force(p, "output")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    groups: dict[str, Any] = {}
    for opt in TARGET_OPTIONS:
        group = groups.get(opt.group) or groups.setdefault(opt.group,
                                                           p.add_argument_group(opt.group))
        group.add_argument(opt.flag, dest=opt.dest, **opt.argparse)
    p.set_defaults(func=cmd_compile)

    p = sub.add_parser(
        "simulate", help="fly a network in closed loop against the blimp model",
        description="Closed-loop simulation (SPEC's episode) of a network against a plant: "
        "the paper's waypoints by default, or the training schedule; writes trajectory.csv, "
        "metrics.json and simulate.png into the output folder.")
    p.add_argument("network", help="network file (snnir JSON)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    add_force(p, "trajectory.csv, metrics.json and simulate.png")
    p.add_argument("--plant", help="plant.json (default: the authors' model at 5 Hz in volts)")
    p.add_argument("--waypoints", default=waypoints_text(),
                   help=f"comma-separated altitudes [m] (default {waypoints_text()})")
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
    p.add_argument("--backend", default="reference", choices=executors,
                   help="executor (default reference, the numpy oracle)")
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


def cmd_infer(args: argparse.Namespace) -> int:
    import numpy as np

    import snnir
    from backends import registry
    from nbcore.console import print_json
    from nbcore.fileio import read_csv, write_csv
    from nbcore.outputs import claim, is_stdout

    to_stdout = is_stdout(args.output)
    if to_stdout and args.json:
        raise UserError("-o - and --json both write on stdout: choose one")
    claim([args.output], force=args.force, inputs=[args.network, args.errors], stdout=True)
    net = snnir.load(args.network, fixed=True)
    table = read_csv(args.errors, required=["error"])
    errors = table["error"]
    bad = np.flatnonzero(~np.isfinite(errors))
    if bad.size:
        raise UserError(f"column 'error' is not a finite number: {errors[bad[0]]!r}",
                        where=f"{args.errors}:{table['__line__'][bad[0]]}")
    controller = registry.compile(net, args.backend)
    rec = controller.run_record(errors)
    u = np.asarray(rec["u"], dtype=np.float64)
    spikes = rec.get("spikes")
    header = ["step", "error", "u"] + (["spikes"] if spikes is not None else [])
    rows = []
    for k in range(errors.shape[0]):
        row: list[Any] = [k, float(errors[k]), float(u[k])]
        if spikes is not None:
            row.append("".join("1" if s else "0" for s in spikes[k]))
        rows.append(row)
    write_csv(args.output, header, rows, meta={"network": args.network, "backend": args.backend})
    summary = {"network": args.network, "backend": args.backend, "steps": int(errors.shape[0]),
               "output": args.output,
               "counters": {k: int(v) for k, v in controller.counters().items()}}
    if args.json:
        print_json(summary)
    elif not to_stdout:
        print(f"wrote {args.output} ({summary['steps']} steps, backend {args.backend})")
    return 0


def cmd_compile(args: argparse.Namespace) -> int:
    import snnir
    from backends import registry
    from nbcore.console import print_json

    claim_compile_output(args.output, force=args.force,
                         inputs=[args.network, *(v for opt in TARGET_OPTIONS
                                                 if isinstance(v := getattr(args, opt.dest),
                                                               str))])
    accepts = registry.get(registry.TARGET, args.target).accepts
    options = {}
    for opt in TARGET_OPTIONS:
        value = getattr(args, opt.dest)
        if value in (None, False):
            continue
        if opt.keyword not in accepts:
            raise UserError(f"{opt.flag} is not an option of --target {args.target}")
        options[opt.keyword] = value
    if "plant" in accepts:
        from blimp.model import load_plant

        options["plant"] = load_plant(options.get("plant")).linear()
    net = snnir.load(args.network, fixed=True)
    info = registry.write(net, args.target, args.output, **options)
    if args.json:
        print_json({"target": args.target, "output": args.output, **info})
    else:
        print(f"wrote {args.output} (target {args.target})")
    return 0


def claim_compile_output(output: str, *, force: bool, inputs: list[Any]) -> None:
    """A target writes a file (nir) or a folder (lava, c): an existing file, or a folder that
    holds anything, is refused without --force (`nbcore.outputs`' rule)."""
    from nbcore.outputs import claim, claim_folder

    out = Path(output)
    if out.is_dir():
        claim_folder(out, (), force=force, inputs=inputs)
        if any(out.iterdir()) and not force:
            raise UserError("the folder exists and is not empty; pass --force to write into "
                            "it (the target's files are replaced)", where=str(out))
    else:
        claim([output], force=force, inputs=inputs)


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    import snnir
    from backends import registry
    from blimp import metrics
    from blimp.actuator import ActuatorConfig
    from blimp.figures import episode_figure
    from blimp.model import load_plant
    from blimp.sensor import SensorConfig
    from blimp.sim import (
        check_dt,
        parse_waypoints,
        simulate,
        training_schedule,
        waypoint_schedule,
    )
    from nbcore.console import print_json
    from nbcore.errors import Diverged
    from nbcore.fileio import finite, write_csv, write_json
    from nbcore.outputs import claim_folder
    from nbcore.provenance import provenance
    from nbcore.resources import require_memory, steps

    files = ["trajectory.csv", "metrics.json"] + ([] if args.no_png else ["simulate.png"])
    out = claim_folder(args.output, files, force=args.force, inputs=[args.network, args.plant])
    net = snnir.load(args.network)
    plant = load_plant(args.plant)
    check_dt(net, plant, where=args.network)
    dt = plant.dt
    # sizes from the arguments, refused before anything is allocated
    if args.training:
        if args.setpoints < 1:
            raise UserError(f"--setpoints must be >= 1, got {args.setpoints}")
        if steps(args.setpoint_hold, dt, "--setpoint-hold") < 1:
            raise UserError(f"--setpoint-hold must be at least one step ({dt:g} s)")
        n_steps = args.setpoints * steps(args.setpoint_hold, dt, "--setpoint-hold")
        flag, value = "--setpoint-hold", args.setpoint_hold
    else:
        n_steps = len(parse_waypoints(args.waypoints)) * steps(args.hold, dt, "--hold")
        flag, value = "--hold", args.hold
    require_memory(n_steps * SIMULATE_BYTES_PER_STEP, flag, value, f"{n_steps} steps")
    if args.delay < 0:
        raise UserError(f"--delay must be >= 0, got {args.delay}")
    delay_steps = steps(args.delay, dt, "--delay")
    require_memory(n_steps * SIMULATE_BYTES_PER_STEP + delay_steps * DELAY_BYTES_PER_STEP,
                   "--delay", args.delay, f"a reading history of {delay_steps} steps")
    if args.training:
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
    sensor = SensorConfig(noise_std=args.noise, delay_steps=delay_steps,
                          dropout_p=args.dropout, outlier_p=args.outliers)
    actuator = (ActuatorConfig(duty_levels=args.duty_levels, servo_flip_s=args.servo_flip,
                               hysteresis=args.hysteresis) if args.actuator else None)
    ctrl = registry.compile(net, args.backend)
    res = simulate(ctrl, plant, refs, seed=args.seed, sensor=sensor, actuator=actuator)
    t = np.arange(refs.shape[1]) * dt
    h_ref, h, alt, u = res["h_ref"][0], res["h"][0], res["altitude"][0], res["u"][0]
    diverged_at = int(res["diverged_step"][0])
    with np.errstate(all="ignore"):
        scores = metrics.compute(h_ref, h, u, dt)
    if diverged_at >= 0:
        scores["rmsae"] = math.inf            # SPEC section 5: a diverged episode scores +inf
    header = ["t", "h_ref", "h_true", "altitude", "u"]
    cols = [t, h_ref, h, alt, u]
    if actuator is not None:
        header.append("u_applied")
        cols.append(res["u_applied"][0])
        scores["control_effort_applied"] = metrics.control_effort(res["u_applied"][0], dt)
    write_csv(out / "trajectory.csv", header, zip(*(c.tolist() for c in cols)), seed=args.seed)
    doc = {
        **scores,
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
    if diverged_at >= 0:
        doc.update(diverged=True, diverged_at_s=diverged_at * dt)
    write_json(out / "metrics.json", finite(doc))
    if diverged_at >= 0:
        raise Diverged(f"the closed loop diverged at t = {diverged_at * dt:g} s (the altitude "
                       f"left float64, SPEC section 5): RMSAE +inf; {out} holds the trajectory "
                       "up to there and metrics.json", where=str(args.network))
    if not args.no_png:
        episode_figure(t, h_ref, h, alt, u, scores, net.kind, out / "simulate.png")
    if args.json:
        print_json(doc)
    else:
        print(f"RMSAE {scores['rmsae']:.3f} m, time in band {100 * scores['time_in_band']:.1f}"
              f" %, effort {scores['control_effort']:.1f} V s -> {out}")
    return 0

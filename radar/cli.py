"""Commands of the `radar` package: simulate, calibrate, altitude, plot, record, replay."""

from __future__ import annotations

import argparse
import math
from typing import Any

from nbcore.outputs import add_force, claim

ALTITUDE_COLUMNS = ("frame", "t", "range", "velocity", "snr_db", "valid", "altitude",
                    "reason", "range_sd", "near_db", "residual_db", "background")
#: Bytes per frame a recording holds in memory while it is simulated or recorded and saved:
#: the complex64 frame (2 x 16 x 64 x 8 B), its copy in the npz buffer, the truth arrays.
FRAME_BYTES = 3 * 2 * 16 * 64 * 8


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's commands to the `neuroblimp` parser."""
    radar = sub.add_parser("radar", help="Position2Go radar: simulate, altitude, plot, record",
                           description="FMCW radar frames to altitude: simulator, pipeline, "
                           "Position2Go adapter.")
    rs = radar.add_subparsers(dest="radar_command", metavar="RADAR_COMMAND")
    radar.set_defaults(func=lambda a: (radar.print_help(), 2)[1])

    p = rs.add_parser("simulate", help="simulate Position2Go frames of a floor below the blimp",
                      description="Simulate a recording (FORMATS.md) of the blimp moving "
                      "between altitudes: extended floor, multipath, near clutter, noise, ADC.")
    p.add_argument("--altitudes", type=float, nargs="+", metavar="M",
                   help="waypoint altitudes in m (required unless --calibration-scene)")
    p.add_argument("--dwell", type=float, default=10.0, help="s at each altitude (10)")
    p.add_argument("--climb-rate", type=float, default=0.3, help="m/s between them (0.3)")
    p.add_argument("--wobble", type=float, default=0.02,
                   help="amplitude of a 7 s bob, m (0.02)")
    p.add_argument("--frames", type=int, help="number of frames (default: the trajectory's)")
    p.add_argument("--snr-db", type=float, default=0.0,
                   help="floor power per complex ADC sample over noise, dB (0)")
    p.add_argument("--snr-ref-range", type=float,
                   help="hold --snr-db at this range and fall as 1/R^2 (default: every range)")
    p.add_argument("--multipath-db", type=float, default=-12.0,
                   help="echo at 2R re the floor, dB (-12)")
    p.add_argument("--no-multipath", action="store_true")
    p.add_argument("--clutter-db", type=float, default=0.0,
                   help="gondola clutter at 8 cm re the floor, dB (0)")
    p.add_argument("--no-clutter", action="store_true", help="no near clutter, no DC offset")
    p.add_argument("--random-scene", action="store_true",
                   help="draw the scene from --seed (radar.simulate.random_scene, FORMATS.md): "
                   "gondola clutter at 3-15 cm, -12..0 dB, a second tone, floor "
                   "reflectivity +-6 dB, a persistent floor (instead of --clutter-db and "
                   "--hardware-seed)")
    p.add_argument("--calibration-scene", action="store_true",
                   help="nothing in view: frames to calibrate the background from")
    p.add_argument("--calibration-out", metavar="CAL.npz",
                   help="also write a background calibration of the same sensor")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hardware-seed", type=int, default=0,
                   help="fixes DC offset, RX phases and clutter phases (0)")
    p.add_argument("-o", "--output", required=True, metavar="FRAMES.npz")
    add_force(p, "outputs")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_simulate)

    p = rs.add_parser("calibrate", help="background (DC + self-clutter) from a recording",
                      description="Mean over frames and chirps of a recording with no floor "
                      "in the gate (or with the floor moving many wavelengths).")
    p.add_argument("frames", metavar="FRAMES.npz")
    p.add_argument("-o", "--output", required=True, metavar="CAL.npz")
    add_force(p, "output")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_calibrate)

    p = rs.add_parser("altitude", help="per-frame range and filtered altitude as CSV",
                      description="Run the range-Doppler pipeline and the altitude filter "
                      "over a recording; CSV columns " + ",".join(ALTITUDE_COLUMNS) + ".")
    p.add_argument("frames", metavar="FRAMES.npz")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="'-': stdout")
    add_force(p, "output")
    _pipeline_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_altitude)

    p = rs.add_parser("plot", help="range-Doppler map and altitude track as PNG")
    p.add_argument("frames", metavar="FRAMES.npz")
    p.add_argument("-o", "--output", required=True, metavar="PNG")
    add_force(p, "output")
    p.add_argument("--frame", type=int, default=0, help="frame whose map is shown (0)")
    _pipeline_args(p)
    p.set_defaults(func=cmd_plot)

    p = rs.add_parser("record", help="record frames from the Position2Go (or the fake)",
                      description="Open the radar's USB-CDC port, start the automatic "
                      "trigger and save N frames as a recording.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--port", help="serial port, e.g. /dev/serial/by-id/*IFX_CDC*")
    src.add_argument("--fake", action="store_true",
                     help="a simulated device on a pseudo-terminal")
    p.add_argument("-n", "--frames", type=int, default=100)
    p.add_argument("--period", type=float, default=0.150, help="frame period, s (0.150)")
    p.add_argument("--packing", default="lsb", choices=("lsb", "msb", "u16le"),
                   help="sample bit packing (radar/PROTOCOL.md; lsb)")
    p.add_argument("--timeout", type=float, default=2.0, help="s without a frame to give up")
    p.add_argument("--fake-disconnect", type=int, metavar="N",
                   help="with --fake: the device is unplugged before frame N (a test)")
    p.add_argument("-o", "--output", required=True, metavar="FRAMES.npz")
    add_force(p, "output")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_record)

    p = rs.add_parser("replay", help="replay a recording at its real rate through the pipeline",
                      description="Feed a recording, at the rate it was taken, to the "
                      "pipeline and filter as the on-board loop would; one line per frame.")
    p.add_argument("frames", metavar="FRAMES.npz")
    p.add_argument("--speed", type=float, default=1.0, help="1 = real time")
    p.add_argument("--fast", action="store_true", help="as fast as possible")
    _pipeline_args(p)
    p.add_argument("--json", action="store_true", help="a JSON summary instead of lines")
    p.set_defaults(func=cmd_replay)


def _pipeline_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("pipeline")
    g.add_argument("--background", metavar="self|none|CAL.npz",
                   help="self: learn the static near-range clutter from the recording itself "
                   "(the default without --calibration); none: fit it with the floor in "
                   "every frame; CAL.npz: subtract a calibration (radar calibrate)")
    g.add_argument("--calibration", metavar="CAL.npz",
                   help="background to subtract (radar calibrate): the same as --background "
                   "CAL.npz, output as before self-calibration")
    g.add_argument("--refine", default="fit", choices=("fit", "parabolic", "none"))
    g.add_argument("--gate", type=float, nargs=2, default=(0.2, 4.0), metavar=("MIN", "MAX"),
                   help="range gate, m (0.2 4.0)")
    g.add_argument("--pfa", type=float, default=1e-3, help="false alarms per frame (1e-3)")
    g.add_argument("--filter", default="authors", choices=("authors", "median", "none"))
    g.add_argument("--max-climb-rate", type=float, default=1.0, help="m/s (1.0)")
    g.add_argument("--stale-timeout", type=float, default=1.0, help="s (1.0)")


def _build(args: argparse.Namespace, params: Any) -> tuple[Any, Any]:
    from radar.calibration import resolve_background
    from radar.filters import AltitudeFilter
    from radar.pipeline import AltitudePipeline, PipelineConfig

    bg = resolve_background(args.background, args.calibration, params)
    cfg = PipelineConfig(refine=args.refine, gate=tuple(args.gate), pfa=args.pfa)
    flt = AltitudeFilter(args.filter, max_climb_rate=args.max_climb_rate,
                         stale_timeout=args.stale_timeout, gate=tuple(args.gate))
    return AltitudePipeline(params, cfg, bg), flt


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from nbcore.console import print_json
    from nbcore.errors import UserError
    from radar.calibration import save_calibration
    from radar.frames import RadarParams, save_recording
    from radar.simulate import Scene, altitude_profile, random_scene, simulate_recording

    if args.random_scene and (args.no_clutter or args.clutter_db != 0.0 or
                              args.hardware_seed != 0):
        raise UserError("--random-scene draws the clutter and the hardware from --seed: "
                        "drop --no-clutter, --clutter-db and --hardware-seed")
    claim([args.output, args.calibration_out], force=args.force)
    params = RadarParams()
    _check_frames(args, params.frame_period)
    common = dict(snr_db=args.snr_db, snr_ref_range=args.snr_ref_range,
                  multipath_db=None if args.no_multipath else args.multipath_db,
                  floor=not args.calibration_scene)
    if args.random_scene:
        scene = random_scene(args.seed, **common)
    else:
        clutter = () if args.no_clutter else \
            ((0.08, args.clutter_db), (0.22, args.clutter_db - 12))
        scene = Scene(clutter=clutter, dc_codes=0.0 if args.no_clutter else 20.0,
                      hardware_seed=args.hardware_seed, **common)  # type: ignore[arg-type]
    if args.calibration_scene:
        n = args.frames or 100
        t, h, v = np.arange(n) * params.frame_period, np.ones(n), np.zeros(n)
    else:
        if not args.altitudes:
            raise UserError("--altitudes is required (or --calibration-scene)")
        t, h, v = altitude_profile(args.altitudes, dwell=args.dwell, climb_rate=args.climb_rate,
                                   frame_period=params.frame_period, wobble=args.wobble)
        if args.frames is not None:
            if args.frames < 1:
                raise UserError(f"--frames must be positive, got {args.frames}")
            reps = -(-args.frames // len(t))
            t = np.arange(args.frames) * params.frame_period
            h, v = np.tile(h, reps)[: args.frames], np.tile(v, reps)[: args.frames]
    rec = simulate_recording(params, scene, h, v, t, seed=args.seed)
    if args.calibration_scene:
        for k in ("truth_range", "truth_velocity"):
            rec.extra.pop(k)
    save_recording(args.output, rec)
    if args.calibration_out:
        n_cal = 100
        cal = simulate_recording(params, scene.without_floor(), np.ones(n_cal),
                                 np.zeros(n_cal), seed=args.seed + 1_000_003)
        save_calibration(args.calibration_out, cal)
    if args.json:
        print_json({"output": args.output, "frames": len(rec), "duration_s": float(t[-1]),
                    "snr_db": args.snr_db, "seed": args.seed,
                    "calibration": args.calibration_out,
                    "scene": {"random": args.random_scene,
                              "clutter": [list(c) for c in scene.clutter],
                              "floor_db": scene.floor_db,
                              "floor_memory": scene.floor_memory,
                              "hardware_seed": scene.hardware_seed}})
    return 0


def _check_frames(args: argparse.Namespace, frame_period: float) -> None:
    """The number of frames the arguments ask for, refused before allocation when memory
    cannot hold the recording (`nbcore.resources`)."""
    from nbcore.errors import UserError
    from nbcore.resources import require_memory

    if args.frames is not None:
        if args.frames < 1:
            raise UserError(f"--frames must be positive, got {args.frames}")
        require_memory(args.frames * FRAME_BYTES, "--frames", args.frames,
                       f"{args.frames} frames")
    if args.altitudes and not args.calibration_scene and args.climb_rate > 0:
        alts = [float(a) for a in args.altitudes]
        climb = sum(abs(b - a) for a, b in zip(alts, alts[1:])) / args.climb_rate
        n = (len(alts) * max(args.dwell, 0.0) + climb) / frame_period
        flag = "--dwell" if len(alts) * args.dwell >= climb else "--climb-rate"
        per = FRAME_BYTES if args.frames is None else 128   # the profile's arrays only
        require_memory(n * per, flag, getattr(args, flag[2:].replace("-", "_")),
                       "the trajectory's frames")


def cmd_calibrate(args: argparse.Namespace) -> int:
    import numpy as np

    from nbcore.console import print_json
    from radar.calibration import save_calibration
    from radar.frames import load_recording

    claim([args.output], force=args.force, inputs=[args.frames])
    rec = load_recording(args.frames)
    bg = save_calibration(args.output, rec)
    if args.json:
        print_json({"output": args.output, "frames": len(rec),
                    "dc_codes": [float(abs(x)) for x in np.mean(bg, axis=1)]})
    return 0


def _run_altitude(args: argparse.Namespace) -> tuple[Any, dict[str, Any], Any, list[str]]:
    from radar.filters import filter_track
    from radar.frames import load_recording
    from radar.pipeline import process_recording

    rec = load_recording(args.frames)
    pipe, flt = _build(args, rec.params)
    out = process_recording(rec.iq, pipe)
    alt, reasons = filter_track(rec.t, out["range"], out["valid"], flt)
    out["altitude"] = alt
    return rec, out, pipe, reasons


def cmd_altitude(args: argparse.Namespace) -> int:
    from collections import Counter

    import numpy as np

    from nbcore.console import print_json
    from nbcore.errors import UserError
    from nbcore.fileio import write_csv
    from nbcore.outputs import is_stdout

    if is_stdout(args.output) and args.json:
        raise UserError("-o - and --json both write on stdout: choose one")
    claim([args.output], force=args.force, inputs=[args.frames, args.calibration], stdout=True)
    rec, out, _, reasons = _run_altitude(args)
    rows = [(i, float(rec.t[i]), _num(out["range"][i]), _num(out["velocity"][i]),
             _num(out["snr_db"][i]), int(out["valid"][i]), _num(out["altitude"][i]),
             str(out["reason"][i]), _num(out["range_sd"][i]), _num(out["near_db"][i]),
             _num(out["residual_db"][i]), str(out["background"][i]))
            for i in range(len(rec))]
    write_csv(args.output, ALTITUDE_COLUMNS, rows,
              meta={"source": str(args.frames), "refine": args.refine,
                    "filter": args.filter, "calibration": args.calibration,
                    "background": args.calibration or args.background or "self"})
    if args.json:
        summary: dict[str, Any] = {
            "output": args.output, "frames": len(rec),
            "valid": int(out["valid"].sum()),
            "reasons": dict(Counter(out["reason"].tolist())),
            "filtered": int(np.isfinite(out["altitude"]).sum()),
            "filter_reasons": dict(Counter(reasons)),
        }
        truth = rec.extra.get("truth_range")
        if truth is not None:
            for key in ("range", "altitude"):
                ok = np.isfinite(out[key])
                err = out[key][ok] - truth[ok]
                summary[f"{key}_rmse_m"] = float(np.sqrt(np.mean(err ** 2))) if ok.any() \
                    else None
        print_json(summary)
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    import numpy as np

    from nbcore.errors import UserError, require
    from nbcore.fileio import savefig

    claim([args.output], force=args.force, inputs=[args.frames, args.calibration])
    require("matplotlib", "sim")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec, out, pipe, _ = _run_altitude(args)
    if not 0 <= args.frame < len(rec):
        raise UserError(f"--frame {args.frame} outside 0..{len(rec) - 1}")
    pm = pipe.range_doppler(rec.iq[args.frame])
    nc = rec.params.n_chirps
    r = np.arange(pm.shape[1]) * pipe.bin_m
    v = (np.arange(nc) - nc // 2) * pipe.dv
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    im = ax0.pcolormesh(r, v, 10 * np.log10(pm + 1e-12), shading="nearest", cmap="viridis")
    ax0.axvspan(*args.gate, color="w", alpha=0.08)
    det = out["range"][args.frame]
    if np.isfinite(det):
        ax0.plot(det, out["velocity"][args.frame], "r+", ms=12)
    ax0.set(xlabel="range (m)", ylabel="range rate (m/s)",
            title=f"range-Doppler map, frame {args.frame}")
    fig.colorbar(im, ax=ax0, label="power (dB)")
    truth = rec.extra.get("truth_range")
    if truth is not None:
        ax1.plot(rec.t, truth, "k-", lw=1, label="truth")
    ax1.plot(rec.t, out["range"], ".", ms=3, alpha=0.6, label="per frame")
    ax1.plot(rec.t, out["altitude"], "-", lw=1.5, label=f"filtered ({args.filter})")
    ax1.set(xlabel="t (s)", ylabel="altitude (m)", title="altitude track")
    ax1.legend(loc="best")
    fig.tight_layout()
    savefig(fig, args.output, dpi=110)
    plt.close(fig)
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    import sys

    from nbcore.console import print_json
    from nbcore.resources import require_memory
    from radar.device import Position2Go
    from radar.frames import save_recording
    from radar.record import record_until

    claim([args.output], force=args.force)
    require_memory(max(args.frames, 0) * FRAME_BYTES, "--frames", args.frames,
                   f"{args.frames} frames")
    fake = None
    if args.fake:
        import numpy as np

        from radar.fake import FakePosition2Go
        from radar.frames import RadarParams
        from radar.simulate import FrameSimulator, Scene

        sim = FrameSimulator(RadarParams(), Scene(clutter=(), dc_codes=0.0))
        rng = np.random.default_rng(0)
        faults = {} if args.fake_disconnect is None else {args.fake_disconnect: "disconnect"}
        fake = FakePosition2Go(lambda n: sim.frame(1.5 + 0.5 * math.sin(0.1 * n), 0.0, rng),
                               packing=args.packing, faults=faults)
    try:
        with Position2Go(fake.port if fake else args.port, packing=args.packing) as dev:
            dev.start(args.period)
            rec, stopped = record_until(dev, args.frames, timeout=args.timeout)
            if stopped is None:
                dev.stop()
    finally:
        if fake is not None:
            fake.close()
    save_recording(args.output, rec)
    if stopped is not None:
        print(f"neuroblimp: warning: recording stopped early ({stopped}): {len(rec)} of "
              f"{args.frames} frames saved to {args.output}", file=sys.stderr)
    if args.json:
        print_json({"output": args.output, "frames": len(rec), "requested": args.frames,
                    "stopped_early": stopped, "skipped": int(rec.extra["skipped"])})
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from collections import Counter

    from nbcore.console import print_json
    from radar.frames import load_recording
    from radar.replay import RecordingExhausted, Replayer

    rec = load_recording(args.frames)
    pipe, flt = _build(args, rec.params)
    reasons: Counter[str] = Counter()
    n = 0
    with Replayer(rec, realtime=not args.fast, speed=args.speed) as src:
        while True:
            try:
                frame = src.read_frame(timeout=1.0)
            except RecordingExhausted:
                break
            if frame is None:
                continue
            det = pipe.process(frame.iq)
            alt = flt.update(frame.t, det.range, det.valid)
            reasons[det.reason] += 1
            n += 1
            if not args.json:
                alt_s = f"{alt:.3f}" if alt is not None else f"- ({flt.reason})"
                print(f"{frame.number:6d} t={frame.t:8.3f} range={det.range:7.3f} "
                      f"snr={det.snr_db:5.1f}dB {det.reason:13s} altitude={alt_s}", flush=True)
    if args.json:
        print_json({"frames": n, "reasons": dict(reasons)})
    return 0

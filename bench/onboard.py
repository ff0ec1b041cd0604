"""The on-board path's costs on this machine, and the C kernel's equality with the references.

    python bench/onboard.py --controller examples/snn.json [--json OUT.json]

Runs from an installed neuroblimp (the Pi's pure-Python wheel) or from the repository; `make
pi-check` runs it on x86 and in the emulated Pi Zero and puts both side by side.

- Equality: random networks of each kind (genomes uniform in their search domains, seed 0) on
  the `c` backend against the numpy reference, and quantized SNNs on `c-fixed` against
  `snnir.fixed`, over errors N(0, 0.6) with ties on edges; both the step path and `run`.
  Counted as equal when every u is the same float64 (`==`). Where numpy's float64 tanh is not
  the C library's (numpy's AVX2/AVX-512 tanh on x86-64), float SNN/ANN differ in the last bits;
  the report says which tanh numpy uses here.
- Per step: `step()` in a Python loop, reference and c (and cpu where it is built), interleaved
  in `--repeats` rounds, the best round per backend (per-step microseconds).
- Radar: one frame through the loop's pipeline and filter (`RadarInput.feed`), frames of the
  simulator rendered beforehand (not timed), best of the rounds.
- Tick: what one 200 ms tick costs on board, estimated as frames per tick (dt / 150 ms) x the
  frame, plus one controller step, the actuator mapping and one flight-log line. Not in it: the
  supervisor, the command port poll, the watchdog heartbeat and sd_notify (each a few system
  calls) and the fsync once a second.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, "") and (Path(__file__).resolve().parent.parent / "snnir").is_dir():
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

KINDS = ("snn", "ann", "pid")


def errors_for(seed: int, n: int) -> np.ndarray:
    from snnir.nodes import PAPER_EDGES

    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, 0.6, n)
    e[::23] = rng.choice(np.asarray(PAPER_EDGES, dtype=np.float64), size=e[::23].shape)
    return e


def numpy_tanh_is_libm() -> bool:
    """Does numpy's float64 tanh give the C library's result (probe of 20000 arguments)?"""
    x = np.random.default_rng(1).normal(0.0, 2.0, 20000)
    return bool(np.array_equal(np.tanh(x), np.array([math.tanh(v) for v in x])))


def equality(n_nets: int, n_steps: int) -> dict[str, Any]:
    import snnir
    from backends.c import runtime
    from snnir import fixed, reference
    from snnir.quantize import quantize

    rng = np.random.default_rng(0)
    out: dict[str, Any] = {}
    for kind in KINDS + ("snn-fixed",):
        base = kind.split("-")[0]
        lay = snnir.layout(base)
        unequal, worst, nets = 0, 0.0, 0
        for i in range(n_nets):
            net = snnir.from_genome(base, rng.uniform(lay.low, lay.high))
            if kind == "snn-fixed":
                net = quantize(net)
                ref = fixed.compile(net)
            else:
                ref = reference.compile(net)
            ctl = runtime.compile(net)
            e = errors_for(100 + i, n_steps)
            want = ref.run(e)
            got_steps = np.array([ctl.step(x) for x in e])
            ctl.reset()
            got_run = ctl.run(e)
            same = np.array_equal(got_steps, want) and np.array_equal(got_run, want) and \
                ctl.counters() == ref.counters()
            unequal += not same
            diff = np.abs(got_run - want) / np.maximum(np.spacing(np.abs(want)), 5e-324)
            worst = max(worst, float(np.max(diff)))
            nets += 1
        out[kind] = {"networks": nets, "steps": n_steps, "unequal_networks": unequal,
                     "max_ulp": worst}
    return out


def step_cost(net: Any, n_steps: int, repeats: int) -> dict[str, float]:
    from backends.c import runtime
    from snnir import reference

    ctls = {"reference": reference.compile(net), "c": runtime.compile(net)}
    try:
        import backends.cpu as cpu
    except ImportError:
        cpu = None
    if cpu is not None and getattr(cpu, "AVAILABLE", False):
        ctls["cpu"] = cpu.compile(net, mode="f64")
    e = errors_for(7, n_steps)
    best = dict.fromkeys(ctls, math.inf)
    for _ in range(repeats):
        for name, ctl in ctls.items():
            ctl.reset()
            step = ctl.step
            t0 = time.perf_counter()
            for x in e:
                step(x)
            best[name] = min(best[name], (time.perf_counter() - t0) / n_steps * 1e6)
    return best


def radar_and_tick(net: Any, n_frames: int, repeats: int, step_us: float) -> dict[str, float]:
    from blimp.actuator import ActuatorMapping
    from hardware.clock import VirtualClock
    from hardware.config import load_config
    from hardware.flightlog import FlightLog
    from hardware.radar_input import RadarInput, build_pipeline
    from radar.calibration import background_from
    from radar.frames import RadarParams
    from radar.simulate import Scene, simulate_recording

    cfg = load_config(None)
    params = RadarParams()
    scene = Scene(snr_db=10.0)
    t = np.arange(n_frames) * params.frame_period
    h = 1.5 + 0.5 * np.sin(t / 5.0)
    v = np.gradient(h, t)
    frames = simulate_recording(params, scene, h, v, t, seed=3).iq
    cal = simulate_recording(params, scene.without_floor(), np.ones(100), np.zeros(100), seed=4)
    frame_us = math.inf
    for _ in range(repeats):
        pipeline, flt = build_pipeline(cfg, params, background_from(cal))
        radar = RadarInput(None, pipeline, flt, VirtualClock(),
                           stale_timeout=cfg.safety.stale_timeout)
        t0 = time.perf_counter()
        for k, iq in enumerate(frames):
            radar.feed(iq, float(t[k]))
        frame_us = min(frame_us, (time.perf_counter() - t0) / n_frames * 1e6)
    mapping = ActuatorMapping(cfg.actuator_config())
    us = np.linspace(-3.3, 3.3, 1000)
    with tempfile.TemporaryDirectory() as tmp:
        log = FlightLog(os.path.join(tmp, "f.csv"), fsync_interval=1e9)
        rest_us = math.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            for k, u in enumerate(us):
                cmd = mapping.command(float(u))
                log.row(0.2 * k, 1.0, None, 1.0, True, cmd.u, cmd.servo_deg, cmd.duty[0], 0.2)
            rest_us = min(rest_us, (time.perf_counter() - t0) / us.shape[0] * 1e6)
        log.close()
    per_tick = net.dt / params.frame_period
    tick_us = per_tick * frame_us + step_us + rest_us
    return {"radar_frame_us": frame_us, "mapping_and_log_us": rest_us,
            "frames_per_tick": per_tick, "tick_us": tick_us,
            "tick_share": tick_us / (net.dt * 1e6)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="On-board costs and the C kernel's equality.")
    ap.add_argument("--controller", required=True, help="the network (snnir JSON) to time")
    ap.add_argument("--steps", type=int, default=2000, help="steps per timing round (2000)")
    ap.add_argument("--repeats", type=int, default=5, help="timing rounds (5)")
    ap.add_argument("--frames", type=int, default=100, help="radar frames per round (100)")
    ap.add_argument("--networks", type=int, default=4, help="random networks per kind (4)")
    ap.add_argument("--equal-steps", type=int, default=300, help="steps per network (300)")
    ap.add_argument("--json", metavar="OUT", help="write the results as JSON")
    args = ap.parse_args(argv)

    import snnir
    from backends.c import runtime

    net = snnir.load(args.controller)
    t0 = time.perf_counter()
    runtime.compile(net)
    first_use_s = time.perf_counter() - t0
    res: dict[str, Any] = {
        "machine": platform.machine(), "python": platform.python_version(),
        "numpy": np.__version__, "numpy_tanh_is_libm": numpy_tanh_is_libm(),
        "c_flags": list(runtime.CFLAGS + runtime.platform_flags()),
        "controller": args.controller, "kernel_load_s": first_use_s,
    }
    res["equality"] = equality(args.networks, args.equal_steps)
    res["step_us"] = step_cost(net, args.steps, args.repeats)
    res["speedup_c_vs_reference"] = res["step_us"]["reference"] / res["step_us"]["c"]
    res.update(radar_and_tick(net, args.frames, args.repeats, res["step_us"]["c"]))
    text = json.dumps(res, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

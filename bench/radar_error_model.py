"""Generate the flight model's per-reading radar error model from the radar `fly --sim` flies.

    .venv/bin/python bench/radar_error_model.py            # regenerate snnir/radar_error_model.json
    .venv/bin/python bench/radar_error_model.py --check    # exit 1 if the stored model is stale

What `fly --sim` does to a true altitude h before the filter sees it (0.2.0 defaults): its frame
source `hardware.sim.SimRadar` renders a Position2Go frame every 150 ms at max(h, 0.05) m and
the range rate of the blimp, in the scene `radar.simulate.random_scene(--seed, snr_db=10)`
(gondola clutter at 3-15 cm, -12..0 dB, a second tone, floor reflectivity +-6 dB, a persistent
floor, multipath at 2R), and `hardware.radar_input.build_pipeline` with the default config runs
the uncalibrated `--background self` pipeline on it (running complex background, warm-up,
still-hover freeze, clutter-aware fit, validity with reasons). That pipeline carries state
from frame to frame, so this script flies it along flight-like paths, one recording per seed
of the scene randomization (`--seeds`, default 100-111: not the seeds 0-2 that the gap table
in BENCHMARKS flies, so that table is an out-of-sample check), through the same `SimRadar`
(its frame clock, random stream and range rate) with the path in place of the blimp:

- start: still at `U(0.6, 1.2)` m, as `fly --sim` waits with the motors off (its blimp does not
  move then), until `safety.resume_valid` (3) valid readings in a row arm the loop; those
  frames are not counted (in the flight model they only decide when its `wait` mode ends, and
  at its 1.0 m start the table gives p_valid ~ 1 there as the frame-alone fit does). The self
  background is not warm when the loop arms (it learns only once the floor moves): every frame
  after arming counts, the warm-up's included, as they reach the controller in `fly --sim`;
- then waypoints held `U(5, 20)` s: in 0.5-3 m, or with probability 0.15 each near the floor
  (0.1-0.5 m, so the next leg is a takeoff from there) or high (3-4.3 m: the gate's top);
  moves between them with a raised-cosine speed profile, peak `U(0.1, 0.8)` m/s; a bob
  (limit cycle) whose amplitude is log-uniform in 0.5 mm - 15 cm (still hovers included) and
  period `U(4, 14)` s, changing smoothly from one waypoint to the next; h >= 0.

Per altitude bin (the grid 0.05 .. 4.5 m in `--step`, each frame in the bin of its h_r =
max(h, 0.05); a bin with fewer than `--min-frames` frames borrows its neighbours' until it has
them): the probability that a frame gives a valid reading, and the mean (bias) and standard
deviation of (reading - h_r) over the valid ones within `--outlier` (15 cm, issue 16's bound on
a valid reading's error) of the truth. The few valid readings further off (the multipath at 2R
taken for the floor, 0.7-0.9 m) are counted (`n_outliers`) but kept out of the gaussian: in
`fly --sim` the filter's plausibility gate rejects such a lone jump, whereas an sd widened by
them would spoil every reading of the model at that altitude. `snnir.flight.RadarErrorModel`
interpolates the table linearly in h:

    valid_n   = U_n < p_valid(h)
    reading_n = h + bias(h) + sd(h) * G_n                 (G_n standard normal)

What the table cannot say: the pipeline's errors are correlated from frame to frame (speckle
and background state) and depend on the range rate; the model draws them independently.

It also processes a fixed sequence of stored frames (`tests/radar/data/error_model_frames.npz`,
a short flight through the check altitudes, created once with `--new-frames`) with a fresh
pipeline, in order, and records the outputs in the model file; `tests/radar/test_error_model.py`
recomputes them and fails when the pipeline changed (its background's state included, which
shapes the later outputs) and the model was not regenerated: regenerating is this one command.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

# bench/radar.py would shadow the radar package when this runs as a script
if sys.path and os.path.abspath(sys.path[0]) == os.path.dirname(os.path.abspath(__file__)):
    sys.path.pop(0)

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODEL_PATH = ROOT / "snnir" / "radar_error_model.json"
FRAMES_PATH = ROOT / "tests" / "radar" / "data" / "error_model_frames.npz"
FORMAT = "neuroblimp-radar-error-model"
VERSION = 2
SNR_DB = 10.0                   # fly --sim's --sim-snr default
SEEDS = tuple(range(100, 112))  # scene randomizations measured (fly --sim --seed S)
#: the check flight: (time s, altitude m) knots; a bob of CHECK_BOB m in CHECK_BOB_S (the
#: rest is still: the start before arming, a still hover at 0.45 m); the seed of its scene
CHECK_KNOTS = ((0.0, 1.0), (0.45, 1.0), (2.4, 0.45), (5.1, 0.45), (8.4, 3.8))
CHECK_BOB = 0.01
CHECK_BOB_S = (0.45, 3.6)
CHECK_SEED = 7
#: flight paths (module docstring)
START = (0.6, 1.2)
HOLD_S = (5.0, 20.0)
MID, LOW, HIGH = (0.5, 3.0), (0.1, 0.5), (3.0, 4.3)
P_LOW = P_HIGH = 0.15
PEAK_SPEED = (0.1, 0.8)
BOB_M = (0.0005, 0.15)
BOB_PERIOD_S = (4.0, 14.0)
FINE_S = 1.0 / 30.0             # the path's grid (the simulated blimp's 30 Hz)
SPEED_BANDS = ((0.0, 0.05), (0.05, 0.25), (0.25, 0.5), (0.5, 2.0))   # m/s, source.by_speed
ALTITUDE_BANDS = ((0.3, 1.0), (1.0, 3.9))                            # m, source.by_speed


def flight_path(rng: np.random.Generator, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """(t, h) on a FINE_S grid from 0 to `duration` s: waypoint holds, smooth moves, a bob."""
    h0 = float(rng.uniform(*START))
    seg_t, seg_h = [0.0], [h0]          # piecewise mean path: (time, altitude) of each knot
    moves: list[tuple[float, float, float, float]] = []      # (t0, t1, a, b) raised cosine
    bob_t, bob_a, bob_p = [0.0], [_log_uniform(rng, *BOB_M)], [rng.uniform(*BOB_PERIOD_S)]
    t, h = 0.0, h0
    while t < duration:
        u = rng.random()
        lo, hi = LOW if u < P_LOW else HIGH if u < P_LOW + P_HIGH else MID
        b = float(rng.uniform(lo, hi))
        vmax = float(rng.uniform(*PEAK_SPEED))
        tm = math.pi * abs(b - h) / (2 * vmax)         # peak speed of a raised cosine
        moves.append((t, t + tm, h, b))
        t += tm
        seg_t.append(t)
        seg_h.append(b)
        bob_t.append(t)
        bob_a.append(_log_uniform(rng, *BOB_M))
        bob_p.append(float(rng.uniform(*BOB_PERIOD_S)))
        t += float(rng.uniform(*HOLD_S))
        seg_t.append(t)
        seg_h.append(b)
        h = b
    tt = np.arange(0.0, duration + 1e-9, FINE_S)
    mean = np.interp(tt, seg_t, seg_h)
    for t0, t1, a, b in moves:
        m = (tt >= t0) & (tt < t1)
        s = (tt[m] - t0) / (t1 - t0)
        mean[m] = a + (b - a) * (1 - np.cos(np.pi * s)) / 2
    amp = np.interp(tt, bob_t, bob_a)
    freq = 1.0 / np.interp(tt, bob_t, bob_p)
    phase = 2 * np.pi * (float(rng.random()) + np.cumsum(freq) * FINE_S)
    return tt, np.maximum(mean + amp * np.sin(phase), 0.0)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


class PathWorld:
    """What `hardware.sim.SimRadar` asks of the simulated blimp (`advance_to`, `v`), from a
    path: still at its first altitude until `arm()`, then the path from that moment on; v is
    the change over the last fine step, as the blimp's 30 Hz steps give it."""

    def __init__(self, t: np.ndarray, h: np.ndarray) -> None:
        self.t, self.h_path = t, h
        self.t_arm: float | None = None
        self.h, self.v = float(h[0]), 0.0

    def arm(self, t: float) -> None:
        self.t_arm = t

    def advance_to(self, t: float) -> float:
        if self.t_arm is None:
            self.h, self.v = float(self.h_path[0]), 0.0
        else:
            s = t - self.t_arm
            self.h = float(np.interp(s, self.t, self.h_path))
            self.v = (self.h - float(np.interp(s - FINE_S, self.t, self.h_path))) / FINE_S
        return self.h


def fly_sim_radar(seed: int, world: Any) -> tuple[Any, Any, Any]:
    """`fly --sim --seed SEED`'s radar with its defaults: (source, pipeline, clock)."""
    from hardware.clock import VirtualClock
    from hardware.config import load_config
    from hardware.radar_input import build_pipeline
    from hardware.sim import SimRadar
    from radar.simulate import random_scene

    cfg = load_config(None)
    clock = VirtualClock()
    source = SimRadar(world, clock, scene=random_scene(seed, snr_db=SNR_DB), seed=seed)
    pipe, _ = build_pipeline(cfg, source.params, None)      # radar.background: self
    return source, pipe, clock


def fly(seed: int, duration: float, path_seed: int) -> dict[str, Any]:
    """One recording: (h_r, valid, range) of every frame after arming, and the pre-arm count."""
    from hardware.config import load_config

    resume = load_config(None).safety.resume_valid
    t, h = flight_path(np.random.default_rng([path_seed, seed, 0xF1]), duration)
    world = PathWorld(t, h)
    source, pipe, _ = fly_sim_radar(seed, world)
    hr, vel, valid, rng_out, reasons = [], [], [], [], []
    run = prearm = 0
    while True:
        frame = source.read_frame()
        h_r = max(world.h, 0.05)
        d = pipe.process(frame.iq)
        if world.t_arm is None:
            prearm += 1
            run = run + 1 if d.valid else 0
            if run >= resume or prearm >= 200:
                world.arm(frame.t)
            continue
        if frame.t - world.t_arm > duration:
            break
        hr.append(h_r)
        vel.append(world.v)
        valid.append(bool(d.valid))
        rng_out.append(float(d.range) if d.valid else math.nan)
        reasons.append(d.reason)
    return {"h": np.array(hr), "v": np.array(vel), "valid": np.array(valid),
            "range": np.array(rng_out),
            "reasons": reasons, "prearm": prearm}


def table(grid: np.ndarray, h: np.ndarray, valid: np.ndarray, rng_out: np.ndarray,
          step: float, min_frames: int, outlier: float) -> dict[str, list[Any]]:
    """The error table on `grid` from every frame's (h_r, valid, reading): p_valid over all
    valid readings, bias and sd over those within `outlier` m of the truth."""
    idx = np.clip(np.rint((h - grid[0]) / step).astype(int), 0, len(grid) - 1)
    err = rng_out - h
    inlier = valid & (np.abs(np.where(valid, err, 0.0)) <= outlier)
    out: dict[str, list[Any]] = {k: [] for k in ("p_valid", "bias", "sd", "n_valid",
                                                 "n_frames", "n_outliers")}
    for i in range(len(grid)):
        w = 0
        while True:
            m = (idx >= i - w) & (idx <= i + w)
            if m.sum() >= min_frames or w >= len(grid):
                break
            w += 1
        e = err[m & inlier]
        n, k = int(m.sum()), int((m & valid).sum())
        out["p_valid"].append(k / n if n else 0.0)
        out["bias"].append(float(e.mean()) if len(e) else 0.0)
        out["sd"].append(float(e.std(ddof=1)) if len(e) > 1 else 0.0)
        out["n_valid"].append(k)
        out["n_frames"].append(n)
        out["n_outliers"].append(k - len(e))
    return out


def measure(seeds: tuple[int, ...], duration: float, step: float, min_frames: int,
            outlier: float, path_seed: int) -> tuple[dict[str, Any], dict[str, Any]]:
    grid = np.round(np.arange(0.05, 4.5 + 1e-9, step), 6)
    parts = [fly(s, duration, path_seed) for s in seeds]
    h = np.concatenate([p["h"] for p in parts])
    speed = np.abs(np.concatenate([p["v"] for p in parts]))
    valid = np.concatenate([p["valid"] for p in parts])
    rng_out = np.concatenate([p["range"] for p in parts])
    reasons: dict[str, int] = {}
    for p in parts:
        for r in p["reasons"]:
            reasons[r] = reasons.get(r, 0) + 1
    res = {"altitude": grid.tolist(), **table(grid, h, valid, rng_out, step, min_frames, outlier)}
    err = np.abs(np.where(valid, rng_out - h, 0.0))
    stats = {"frames": int(len(h)), "prearm_frames": [p["prearm"] for p in parts],
             "outliers": int((err > outlier).sum()), "max_valid_error": float(err.max()),
             "reasons": dict(sorted(reasons.items())),
             "valid_share": float(valid.mean()) if len(h) else 0.0,
             "by_speed": by_speed(h, speed, valid, rng_out, outlier)}
    return res, stats


def by_speed(h: np.ndarray, speed: np.ndarray, valid: np.ndarray, rng_out: np.ndarray,
             outlier: float) -> list[dict[str, Any]]:
    """What the table leaves out: p_valid, bias and sd per band of |range rate|, in two bands
    of altitude."""
    err = np.where(valid, rng_out - h, 0.0)
    out = []
    for a, b in ALTITUDE_BANDS:
        inside = (h >= a) & (h < b)
        for lo, hi in SPEED_BANDS:
            m = inside & (speed >= lo) & (speed < hi)
            e = err[m & valid & (np.abs(err) <= outlier)]
            out.append({"altitude": [a, b], "speed": [lo, hi], "frames": int(m.sum()),
                        "p_valid": float((m & valid).sum() / m.sum()) if m.sum() else None,
                        "bias": float(e.mean()) if len(e) else None,
                        "sd": float(e.std(ddof=1)) if len(e) > 1 else None})
    return out


# ----------------------------------------------------------------------------- the check


def check_frames() -> tuple[np.ndarray, np.ndarray]:
    """The check flight rendered in `fly --sim --seed CHECK_SEED`'s scene: (frames, altitudes)."""
    kt, kh = zip(*CHECK_KNOTS)
    t = np.arange(0.0, kt[-1] + 1e-9, FINE_S)
    bob = (t > CHECK_BOB_S[0]) & (t < CHECK_BOB_S[1])
    h = np.interp(t, kt, kh) + CHECK_BOB * np.sin(2 * np.pi * (t - CHECK_BOB_S[0]) / 1.7) * bob
    world = PathWorld(t, h)
    world.arm(0.0)
    source, _, _ = fly_sim_radar(CHECK_SEED, world)
    frames, alts = [], []
    while True:
        f = source.read_frame()
        if f.t > kt[-1]:
            break
        frames.append(f.iq)
        alts.append(world.h)
    return np.stack(frames), np.array(alts)


def make_frames(path: Path) -> None:
    """Store the check frames (ADC codes as int16 I/Q, in order) and their true altitudes."""
    frames, alts = check_frames()
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, i=frames.real.astype(np.int16), q=frames.imag.astype(np.int16),
                        altitudes=alts)


def load_frames(path: Path = FRAMES_PATH) -> np.ndarray:
    with np.load(path, allow_pickle=False) as z:
        return (z["i"].astype(np.float32) + 1j * z["q"].astype(np.float32)).astype(np.complex64)


def outputs_on(pipe: Any, frames: np.ndarray) -> list[list[float | bool | None]]:
    """[range (NaN -> None), valid] of the pipeline on each frame in order, ranges rounded to
    1e-9 m (the self pipeline's state carries from one frame to the next)."""
    out: list[list[float | bool | None]] = []
    for f in frames:
        d = pipe.process(f)
        r = None if not np.isfinite(d.range) else round(float(d.range), 9)
        out.append([r, bool(d.valid)])
    return out


def digest(outputs: list[list[Any]]) -> str:
    return hashlib.sha256(json.dumps(outputs).encode()).hexdigest()[:16]


def check_outputs(pipeline: Any = None) -> list[list[Any]]:
    """The outputs of a fresh `fly --sim` pipeline (or `pipeline`) on the stored frames."""
    if pipeline is None:
        from hardware.config import load_config
        from hardware.radar_input import build_pipeline
        from radar.frames import RadarParams

        pipeline, _ = build_pipeline(load_config(None), RadarParams(), None)
    return outputs_on(pipeline, load_frames())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=MODEL_PATH)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS),
                    help="scene seeds (fly --sim --seed), one recording each (100..111)")
    ap.add_argument("--duration", type=float, default=180.0,
                    help="seconds of flight per recording after arming (180)")
    ap.add_argument("--step", type=float, default=0.05, help="altitude grid step, m (0.05)")
    ap.add_argument("--min-frames", type=int, default=30,
                    help="frames a bin needs before it borrows its neighbours' (30)")
    ap.add_argument("--outlier", type=float, default=0.15,
                    help="a valid reading further off (m) counts in p_valid, not in bias "
                    "and sd (0.15)")
    ap.add_argument("--path-seed", type=int, default=0, help="seed of the flight paths (0)")
    ap.add_argument("--new-frames", action="store_true", help="(re)create the check frames")
    ap.add_argument("--check", action="store_true",
                    help="only compare the stored model's check outputs with the pipeline's")
    args = ap.parse_args(argv)
    from hardware.realtime import single_threaded_math

    single_threaded_math()                       # as fly --sim runs the pipeline
    if args.new_frames or not FRAMES_PATH.exists():
        make_frames(FRAMES_PATH)
    outs = check_outputs()
    if args.check:
        stored = json.loads(MODEL_PATH.read_text())
        ok = stored.get("check", {}).get("digest") == digest(outs)
        print("up to date" if ok else "STALE: regenerate with bench/radar_error_model.py")
        return 0 if ok else 1
    seeds = tuple(args.seeds)
    res, stats = measure(seeds, args.duration, args.step, args.min_frames, args.outlier,
                         args.path_seed)
    from nbcore.fileio import write_json
    from nbcore.provenance import provenance

    write_json(args.out, {
        "format": FORMAT, "version": VERSION,
        "provenance": provenance(seed=args.path_seed),
        "source": {"scene": f"radar.simulate.random_scene(seed, snr_db={SNR_DB:g}) "
                            "(fly --sim default)",
                   "pipeline": "hardware.radar_input.build_pipeline(defaults): background self",
                   "frames": "hardware.sim.SimRadar on flight paths (bench/radar_error_model.py)",
                   "seeds": list(seeds), "duration_s": args.duration,
                   "path_seed": args.path_seed, "min_frames": args.min_frames,
                   "outlier": args.outlier,
                   **stats, "command": "bench/radar_error_model.py"},
        **res,
        "check": {"frames": str(FRAMES_PATH.relative_to(ROOT)), "outputs": outs,
                  "digest": digest(outs)},
    })
    print(f"wrote {args.out}: {stats['frames']} frames, {100 * stats['valid_share']:.1f} % "
          f"valid, reasons {stats['reasons']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Generate the flight model's per-reading radar error model from the current radar pipeline.

    .venv/bin/python bench/radar_error_model.py            # regenerate snnir/radar_error_model.json
    .venv/bin/python bench/radar_error_model.py --check    # exit 1 if the stored model is stale

What `fly --sim` does to a true altitude h before the filter sees it: a Position2Go frame is
rendered at max(h, 0.05) m (`radar.simulate.FrameSimulator`, the `fly --sim` scene: SNR 10 dB per
sample, the default clutter, multipath and ADC), calibrated with a floor-free recording, and
processed by `radar.pipeline.AltitudePipeline` with `hardware.config`'s default settings. This
script measures, on a grid of altitudes with range rates drawn in +-`--max-speed` m/s, per
altitude: the probability that a frame gives a valid detection, and the mean (bias) and standard
deviation of (reading - h) over the valid ones. `snnir.flight.RadarErrorModel` interpolates the
table linearly in h:

    valid_n   = U_n < p_valid(h)
    reading_n = h + bias(h) + sd(h) * G_n                 (G_n standard normal)

It also processes a fixed set of stored frames (`tests/radar/data/error_model_frames.npz`,
created once with `--new-frames`) and records the pipeline's outputs on them in the model file;
`tests/radar/test_error_model.py` recomputes them and fails when the pipeline changed and the
model was not regenerated (the radar issue rewrites the pipeline: regenerating is this one
command).
"""

from __future__ import annotations

import argparse
import hashlib
import json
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
VERSION = 1
#: altitudes of the stored check frames [m]
CHECK_ALTITUDES = (0.15, 0.3, 0.6, 1.0, 1.7, 2.5, 3.3, 3.9)


def pipeline_and_sim(seed: int = 0) -> tuple[Any, Any, Any]:
    """The `fly --sim` radar: (pipeline, frame simulator, background)."""
    from hardware.config import BlimpConfig
    from hardware.radar_input import build_pipeline
    from radar.calibration import background_from
    from radar.frames import RadarParams
    from radar.simulate import FrameSimulator, Scene, simulate_recording

    params = RadarParams()
    scene = Scene(snr_db=10.0)
    n = 100
    rec = simulate_recording(params, scene.without_floor(), np.ones(n), np.zeros(n),
                             seed=seed + 12345)
    bg = background_from(rec)
    pipe, _ = build_pipeline(BlimpConfig(), params, bg)
    return pipe, FrameSimulator(params, scene), bg


def outputs_on(pipe: Any, frames: np.ndarray) -> list[list[float | bool]]:
    """[range (NaN -> None), valid] of the pipeline on each frame, ranges rounded to 1e-9 m."""
    out = []
    for f in frames:
        d = pipe.process(f)
        r = None if not np.isfinite(d.range) else round(float(d.range), 9)
        out.append([r, bool(d.valid)])
    return out


def digest(outputs: list[list[Any]]) -> str:
    return hashlib.sha256(json.dumps(outputs).encode()).hexdigest()[:16]


def make_frames(path: Path, seed: int = 7) -> None:
    """Store the check frames (ADC codes as int16 I/Q) and their calibration background."""
    _, sim, bg = pipeline_and_sim()
    rng = np.random.default_rng(seed)
    frames = np.stack([sim.frame(h, 0.1, rng) for h in CHECK_ALTITUDES])
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, i=frames.real.astype(np.int16), q=frames.imag.astype(np.int16),
                        background=bg.astype(np.complex128),
                        altitudes=np.array(CHECK_ALTITUDES))


def load_frames(path: Path = FRAMES_PATH) -> tuple[np.ndarray, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        frames = (z["i"].astype(np.float32) + 1j * z["q"].astype(np.float32)).astype(np.complex64)
        return frames, z["background"]


def check_outputs() -> list[list[Any]]:
    """The current pipeline's outputs on the stored frames."""
    from hardware.config import BlimpConfig
    from hardware.radar_input import build_pipeline
    from radar.frames import RadarParams

    frames, bg = load_frames()
    pipe, _ = build_pipeline(BlimpConfig(), RadarParams(), bg)
    return outputs_on(pipe, frames)


def measure(grid: np.ndarray, per_point: int, max_speed: float, seed: int) -> dict[str, Any]:
    pipe, sim, _ = pipeline_and_sim(seed)
    rng = np.random.default_rng([seed, 0xE440])
    p_valid, bias, sd, n_valid = [], [], [], []
    for h in grid:
        errs = []
        for _ in range(per_point):
            v = float(rng.uniform(-max_speed, max_speed))
            d = pipe.process(sim.frame(max(float(h), 0.05), v, rng))
            if d.valid:
                errs.append(d.range - h)
        e = np.array(errs)
        p_valid.append(len(e) / per_point)
        n_valid.append(len(e))
        bias.append(float(e.mean()) if len(e) else 0.0)
        sd.append(float(e.std(ddof=1)) if len(e) > 1 else 0.0)
    return {"altitude": grid.tolist(), "p_valid": p_valid, "bias": bias, "sd": sd,
            "n_valid": n_valid}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=MODEL_PATH)
    ap.add_argument("--per-point", type=int, default=60, help="frames per altitude (60)")
    ap.add_argument("--step", type=float, default=0.05, help="altitude grid step, m (0.05)")
    ap.add_argument("--max-speed", type=float, default=0.5, help="|range rate| drawn, m/s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--new-frames", action="store_true", help="(re)create the check frames")
    ap.add_argument("--check", action="store_true",
                    help="only compare the stored model's check outputs with the pipeline's")
    args = ap.parse_args(argv)
    if args.new_frames or not FRAMES_PATH.exists():
        make_frames(FRAMES_PATH)
    outs = check_outputs()
    if args.check:
        stored = json.loads(MODEL_PATH.read_text())
        ok = stored.get("check", {}).get("digest") == digest(outs)
        print("up to date" if ok else "STALE: regenerate with bench/radar_error_model.py")
        return 0 if ok else 1
    grid = np.round(np.arange(0.05, 4.5 + 1e-9, args.step), 6)
    table = measure(grid, args.per_point, args.max_speed, args.seed)
    from nbcore.fileio import write_json
    from nbcore.provenance import provenance

    write_json(args.out, {
        "format": FORMAT, "version": VERSION,
        "provenance": provenance(seed=args.seed),
        "source": {"scene": "radar.simulate.Scene(snr_db=10.0) (fly --sim default)",
                   "pipeline": "hardware.radar_input.build_pipeline(BlimpConfig())",
                   "per_point": args.per_point, "max_speed": args.max_speed,
                   "command": "bench/radar_error_model.py"},
        **table,
        "check": {"frames": str(FRAMES_PATH.relative_to(ROOT)), "outputs": outs,
                  "digest": digest(outs)},
    })
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

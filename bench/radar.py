"""Radar pipeline benchmark: accuracy vs the authors' method, and time per frame on one core.

    .venv/bin/python bench/radar.py [--frames 400] [--seed 0] [--json OUT.json]

Scenes: the simulator's defaults (64-scatterer floor, 3 deg footprint, multipath at 2R -12 dB,
gondola clutter at 8 cm as strong as the floor and envelope at 22 cm 12 dB below, DC offset
20 codes, 12-bit ADC), waypoint trajectories inside each band at 0.3 m/s with a 2 cm bob.
Ours: calibrated background subtraction + fit refinement; the authors': per-chirp mean removal,
256-point FFT peak, no interpolation. Both filtered by the authors' 15/9 window.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

# this file is named radar.py: keep its folder from shadowing the radar package
if sys.path and os.path.abspath(sys.path[0]) == os.path.dirname(os.path.abspath(__file__)):
    sys.path.pop(0)

import numpy as np  # noqa: E402

from radar.calibration import background_from  # noqa: E402
from radar.filters import AltitudeFilter, filter_track  # noqa: E402
from radar.frames import RadarParams  # noqa: E402
from radar.pipeline import AltitudePipeline, authors_range  # noqa: E402
from radar.simulate import Scene, altitude_profile, simulate_recording  # noqa: E402

SNRS = (-10.0, -5.0, 0.0, 10.0)
BANDS = ((0.8, 4.0), (0.3, 0.8))


def _stats(err: np.ndarray) -> tuple[float, float]:
    err = err[np.isfinite(err)]
    if not len(err):
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err)))


def accuracy(params: RadarParams, n_frames: int, seed: int) -> list[dict]:
    rows = []
    for bi, (lo, hi) in enumerate(BANDS):
        rng = np.random.default_rng([seed, bi])
        way = rng.uniform(lo + 0.03, hi - 0.03, 40)
        t, h, v = altitude_profile(way, dwell=3.0, climb_rate=0.3,
                                   frame_period=params.frame_period, wobble=0.02)
        t, h, v = t[:n_frames], h[:n_frames], v[:n_frames]
        _, _, v0 = altitude_profile(way, dwell=3.0, climb_rate=0.3,
                                    frame_period=params.frame_period)
        moving = np.abs(v0[: len(t)]) > 1e-9
        # hovering: no transit within the last 15 frames (the authors' window)
        hover = ~np.convolve(moving, np.ones(15), "full")[: len(t)].astype(bool)
        for si, snr in enumerate(SNRS):
            scene = Scene(snr_db=snr)
            rec = simulate_recording(params, scene, h, v, t, seed=seed * 1000 + bi * 10 + si)
            cal = simulate_recording(params, scene.without_floor(), np.ones(100),
                                     np.zeros(100), seed=seed * 1000 + 500 + si)
            pipe = AltitudePipeline(params, background=background_from(cal))
            dets = [pipe.process(f) for f in rec.iq]
            ours = np.array([d.range for d in dets])
            valid = np.array([d.valid for d in dets])
            theirs = np.array([authors_range(f, params) for f in rec.iq])
            f_ours, _ = filter_track(t, ours, valid, AltitudeFilter(gate=(0.0, 4.5)))
            f_theirs, _ = filter_track(t, theirs, np.ones(len(t), bool),
                                       AltitudeFilter(gate=(0.0, 4.5)))
            row = {"band": f"{lo}-{hi} m", "snr_db": snr, "frames": len(t),
                   "valid": float(valid.mean())}
            for name, x in (("ours", ours), ("authors", theirs), ("ours_filtered", f_ours),
                            ("authors_filtered", f_theirs)):
                rmse, mx = _stats(x - h)
                row[f"{name}_rmse_cm"] = 100 * rmse
                row[f"{name}_max_cm"] = 100 * mx
            row["ours_filtered_hover_rmse_cm"] = 100 * _stats((f_ours - h)[hover])[0]
            row["authors_filtered_hover_rmse_cm"] = 100 * _stats((f_theirs - h)[hover])[0]
            rows.append(row)
    return rows


def timing(params: RadarParams, n: int = 2000) -> dict:
    scene = Scene(snr_db=-5.0)
    rec = simulate_recording(params, scene, np.full(50, 2.0), np.full(50, 0.1), seed=7)
    bg = background_from(simulate_recording(params, scene.without_floor(), np.ones(20),
                                            np.zeros(20), seed=8))
    out = {}
    for name, fn in (("ours_fit", AltitudePipeline(params, background=bg).process),
                     ("authors", lambda f: authors_range(f, params))):
        for f in rec.iq[:20]:
            fn(f)
        ts = np.empty(n)
        for i in range(n):
            f = rec.iq[i % len(rec)]
            t0 = time.perf_counter()
            fn(f)
            ts[i] = time.perf_counter() - t0
        out[name] = {"median_ms": 1e3 * float(np.median(ts)),
                     "p99_ms": 1e3 * float(np.percentile(ts, 99))}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the figures as JSON")
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})   # one core
    params = RadarParams()
    rows = accuracy(params, args.frames, args.seed)
    tm = timing(params)
    print("| band | SNR/sample | valid | ours RMSE / max (cm) | authors RMSE / max (cm) | "
          "ours filtered RMSE / max | authors filtered RMSE / max | filtered, hovering: ours / "
          "authors |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['band']} | {r['snr_db']:+.0f} dB | {100 * r['valid']:.1f} % | "
              f"{r['ours_rmse_cm']:.2f} / {r['ours_max_cm']:.1f} | "
              f"{r['authors_rmse_cm']:.2f} / {r['authors_max_cm']:.1f} | "
              f"{r['ours_filtered_rmse_cm']:.2f} / {r['ours_filtered_max_cm']:.1f} | "
              f"{r['authors_filtered_rmse_cm']:.2f} / {r['authors_filtered_max_cm']:.1f} | "
              f"{r['ours_filtered_hover_rmse_cm']:.2f} / "
              f"{r['authors_filtered_hover_rmse_cm']:.2f} |")
    print()
    for name, t in tm.items():
        print(f"time per frame, one core, {name}: median {t['median_ms']:.3f} ms, "
              f"p99 {t['p99_ms']:.3f} ms")
    if args.json:
        from nbcore.fileio import write_json
        from nbcore.provenance import provenance

        write_json(args.json, {"accuracy": rows, "timing": tm,
                               "provenance": provenance(seed=args.seed)})
    return 0


if __name__ == "__main__":
    sys.exit(main())

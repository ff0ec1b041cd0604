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

# the benchmark runs on one core (main): one BLAS thread, or two would share it
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from nbcore.errors import UserError  # noqa: E402
from radar.background import SelfBackground  # noqa: E402
from radar.calibration import background_from  # noqa: E402
from radar.filters import AltitudeFilter, filter_track  # noqa: E402
from radar.frames import RadarParams  # noqa: E402
from radar.pipeline import AltitudePipeline, PipelineConfig, authors_range  # noqa: E402
from radar.simulate import (  # noqa: E402
    Scene,
    altitude_profile,
    random_scene,
    simulate_recording,
)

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


UNCAL_SEEDS = 5
HOVER_ALTITUDES = (0.5, 1.0, 2.0)
BASELINE_REV = "72505af"   # the pipeline before issue 16 (the first release's)
# its calibrated pipeline's median and p99 per frame as issue 16 quotes them (BENCHMARKS, the
# 0.1.0 figures: "Intel Xeon dev machine", one core)
FIRST_CALIBRATED_MS = (0.146, 0.272)


def baseline_pipeline(rev: str):
    """`AltitudePipeline` of radar/pipeline.py at git revision `rev` (today's, to compare)."""
    import importlib.util
    import subprocess
    import tempfile

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    src = subprocess.run(["git", "-C", root, "show", f"{rev}:radar/pipeline.py"],
                         check=True, capture_output=True, text=True).stdout
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as fh:
        fh.write(src)
    spec = importlib.util.spec_from_file_location(f"radar_pipeline_{rev}", fh.name)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod          # dataclasses look their module up
    spec.loader.exec_module(mod)
    os.unlink(fh.name)
    return mod.AltitudePipeline


def _uncal_trajectory(params: RadarParams, band: tuple[float, float], seed: int,
                      n_frames: int, bob: float, climb_rate: float = 0.3):
    lo, hi = band
    if lo == hi:      # a still hover
        t = np.arange(n_frames) * params.frame_period
        w = 2 * np.pi / 7.0
        return t, lo + bob * np.sin(w * t), bob * w * np.cos(w * t)
    rng = np.random.default_rng([seed, 16, int(lo * 100)])
    way = rng.uniform(lo + 0.03, hi - 0.03, 40)
    t, h, v = altitude_profile(way, dwell=3.0, climb_rate=climb_rate,
                               frame_period=params.frame_period, wobble=bob)
    return t[:n_frames], h[:n_frames], v[:n_frames]


def _targets_scene(seed: int, snr_db: float = -5.0) -> Scene:
    """The scene of the issue's targets: `random_scene` per recording (clutter 3-15 cm at
    -12..0 dB, a second tone, floor +-6 dB), multipath at 2R -12 dB, -5 dB per sample (or
    `snr_db`)."""
    return random_scene(1600 + seed, snr_db=snr_db, multipath_db=-12.0)


def issue_scene(seed: int) -> Scene:
    """The scene the issue was filed on: gondola clutter at 8 cm, -6 dB (and the envelope's
    tone 12 dB below it at 22 cm, as in `Scene()`), no DC offset, multipath at 2R -12 dB,
    -5 dB per sample, a new floor every frame; the hardware's phases drawn per seed."""
    return Scene(snr_db=-5.0, clutter=((0.08, -6.0), (0.22, -18.0)), dc_codes=0.0,
                 hardware_seed=seed)


ISSUE_BAND = (0.8, 3.8)
#: climbs and descents at the speed where a floor within a resolution cell of the near range
#: loses to its echo at 2R without a background (the half-range check's case), at `fly
#: --sim`'s 10 dB per sample (at -5 dB no reading without a background survives there, right
#: or wrong)
FAST_BAND, FAST_RATE, FAST_SNR_DB = (0.6, 1.1), 0.65, 10.0


class FixedBackground(SelfBackground):
    """A self background that is the calibration from the start and learns nothing: the
    self pipeline's fit and gates with a perfect background (the "self, perfect bg" rows)."""

    def __init__(self, params: RadarParams, background: np.ndarray) -> None:
        super().__init__(params)
        self._fixed = np.asarray(background, complex)
        self.state = "frozen"

    @property
    def usable(self) -> bool:
        return True

    @property
    def value(self) -> np.ndarray:
        return self._fixed

    def observe(self, iq: np.ndarray, **kw: object) -> None:
        pass


def uncalibrated(params: RadarParams, n_frames: int, seeds: int, baseline: str) -> list[dict]:
    """No calibration file for the uncalibrated rows, a calibration of the same scene for the
    calibrated one: the targets' scene (`_targets_scene`) per band and still hover, and the
    scene the issue was filed on (`issue_scene`, hover 0.8-3.8 m with a 5 mm bob)."""
    old = baseline_pipeline(baseline)
    cases = [(f"{lo}-{hi} m", (lo, hi), 0.005, _targets_scene, 0.3) for lo, hi in BANDS] + \
        [(f"still {a} m", (a, a), None, _targets_scene, 0.3) for a in HOVER_ALTITUDES] + \
        [(f"issue scene {ISSUE_BAND[0]}-{ISSUE_BAND[1]} m", ISSUE_BAND, 0.005, issue_scene,
          0.3)] + \
        [(f"{FAST_BAND[0]}-{FAST_BAND[1]} m at {FAST_RATE} m/s, {FAST_SNR_DB:g} dB",
          FAST_BAND, 0.005, lambda s: _targets_scene(s, FAST_SNR_DB), FAST_RATE)]
    rows = []
    for name, band, bob, make_scene, rate in cases:
        keys = ["calibrated", "today_none", "self", "self, perfect bg", "none", "authors"]
        unchecked = rate == FAST_RATE      # what the half-range check changes (issue 16)
        if unchecked:
            keys[3:3] = ["self, no half-range check"]
        acc: dict[str, list] = {k: [] for k in keys}
        for s in range(seeds):
            scene = make_scene(s)
            b = bob if bob is not None else 0.001 * s / max(seeds - 1, 1)   # 0..1 mm
            t, h, v = _uncal_trajectory(params, band, s, n_frames, b, rate)
            rec = simulate_recording(params, scene, h, v, t, seed=16000 + s)
            cal = simulate_recording(params, scene.without_floor(), np.ones(100),
                                     np.zeros(100), seed=16500 + s)
            perfect = AltitudePipeline(params, background="self")
            perfect.self_background = FixedBackground(params, background_from(cal))
            pipes = {"calibrated": AltitudePipeline(params, background=background_from(cal)),
                     "today_none": old(params),
                     "self": AltitudePipeline(params, background="self"),
                     "self, perfect bg": perfect,
                     "none": AltitudePipeline(params, background="none")}
            if unchecked:
                pipes["self, no half-range check"] = AltitudePipeline(
                    params, PipelineConfig(half_range_check=False), background="self")
            for key, pipe in pipes.items():
                dets = [pipe.process(f) for f in rec.iq]
                r = np.array([d.range if d.valid else np.nan for d in dets])
                acc[key].append(r - h)
            acc["authors"].append(np.array([authors_range(f, params) for f in rec.iq]) - h)
        for key, errs in acc.items():
            e = np.concatenate(errs)
            ok = np.isfinite(e)
            rmse, mx = _stats(e)
            rows.append({"case": name, "pipeline": key, "frames": int(len(e)),
                         "valid": float(ok.mean()),
                         # None: no valid reading (JSON has no NaN)
                         "rmse_cm": 100 * rmse if ok.any() else None,
                         "max_cm": 100 * mx if ok.any() else None,
                         "over_15cm": int((np.abs(e[ok]) > 0.15).sum())})
    return rows


TIMING_BLOCK = 50      # frames per turn of each timed case


def timing(params: RadarParams, n: int = 2000, baseline: str | None = None) -> dict:
    scene = Scene(snr_db=-5.0)
    rec = simulate_recording(params, scene, np.full(50, 2.0), np.full(50, 0.1), seed=7)
    bg = background_from(simulate_recording(params, scene.without_floor(), np.ones(20),
                                            np.zeros(20), seed=8))
    out = {}
    scene16 = random_scene(1600, snr_db=-5.0, multipath_db=-12.0)
    t16, h16, v16 = _uncal_trajectory(params, BANDS[0], 0, 50, 0.005)
    rec16 = simulate_recording(params, scene16, h16, v16, t16, seed=7)
    cases = [("ours_fit (calibrated)", AltitudePipeline(params, background=bg).process,
              rec.iq),
             ("ours self (no calibration)",
              AltitudePipeline(params, background="self").process, rec16.iq),
             ("ours none (no calibration)",
              AltitudePipeline(params, background="none").process, rec16.iq),
             ("authors", lambda f: authors_range(f, params), rec.iq)]
    if baseline:
        old = baseline_pipeline(baseline)
        cases.insert(1, (f"today {baseline} (no calibration)", old(params).process, rec16.iq))
        # its calibrated row (every revision takes a background array): the code whose time
        # issue 16 quoted (0.146 ms on the machine of the 0.1.0 figures), so the time of
        # today's rows on that machine is theirs x 0.146 / this row's, in the same run
        cases.insert(2, (f"{baseline} calibrated", old(params, background=bg).process, rec.iq))
        try:        # a revision with the self background: its self row too
            cases.insert(2, (f"{baseline} self (no calibration)",
                             old(params, background="self").process, rec16.iq))
        except (TypeError, ValueError, UserError):
            pass
    # the cases take turns, TIMING_BLOCK frames each, so that the machine's load (shared)
    # moves every case alike; each pipeline still sees its frames in order
    for _, fn, frames in cases:
        for f in frames[:20]:
            fn(f)
    ts = {name: np.empty(n) for name, _, _ in cases}
    for start in range(0, n, TIMING_BLOCK):
        for name, fn, frames in cases:
            for i in range(start, min(start + TIMING_BLOCK, n)):
                f = frames[i % len(frames)]
                t0 = time.perf_counter()
                fn(f)
                ts[name][i] = time.perf_counter() - t0
    for name, _, _ in cases:
        out[name] = {"median_ms": 1e3 * float(np.median(ts[name])),
                     "p99_ms": 1e3 * float(np.percentile(ts[name], 99))}
    ref = out["ours_fit (calibrated)"]
    for t in out.values():      # the load moves every figure alike: compare the ratios
        t["median_x_calibrated"] = t["median_ms"] / ref["median_ms"]
        t["p99_x_calibrated"] = t["p99_ms"] / ref["p99_ms"]
        t["median_x_authors"] = t["median_ms"] / out["authors"]["median_ms"]
        t["p99_x_authors"] = t["p99_ms"] / out["authors"]["p99_ms"]
    base = out.get(f"{baseline} calibrated")
    if baseline == BASELINE_REV and base:
        # the first release's calibrated pipeline took FIRST_CALIBRATED_MS on the machine of
        # issue 16's figures: each row at that machine's speed (scaled by this run's ratio)
        for t in out.values():
            t["median_ms_issue_machine"] = t["median_ms"] * FIRST_CALIBRATED_MS[0] / \
                base["median_ms"]
            t["p99_ms_issue_machine"] = t["p99_ms"] * FIRST_CALIBRATED_MS[1] / base["p99_ms"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the figures as JSON")
    ap.add_argument("--seeds", type=int, default=UNCAL_SEEDS,
                    help="recordings (random scenes) per uncalibrated case")
    ap.add_argument("--baseline", default=BASELINE_REV,
                    help="git revision whose radar/pipeline.py gives the 'today' rows")
    ap.add_argument("--only", choices=("calibrated", "uncalibrated", "timing"),
                    help="run one part only")
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})   # one core
    params = RadarParams()
    rows = accuracy(params, args.frames, args.seed) if args.only in (None, "calibrated") \
        else []
    unc = uncalibrated(params, args.frames, args.seeds, args.baseline) \
        if args.only in (None, "uncalibrated") else []
    tm = timing(params, baseline=args.baseline) if args.only in (None, "timing") else {}
    if rows:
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
    if unc:
        print()
        print("| case (no calibration file unless calibrated) | pipeline | valid | "
              "RMSE over valid (cm) | max over valid (cm) | valid > 15 cm off |")
        print("|---|---|---|---|---|---|")
        for r in unc:
            rmse = "-" if r["rmse_cm"] is None else f"{r['rmse_cm']:.2f}"
            mx = "-" if r["max_cm"] is None else f"{r['max_cm']:.1f}"
            print(f"| {r['case']} | {r['pipeline']} | {100 * r['valid']:.1f} % | "
                  f"{rmse} | {mx} | {r['over_15cm']} |")
    print()
    if tm:
        load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
        print(f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} "
              f"on {os.cpu_count()} cores (times are only comparable side by side)")
    for name, t in tm.items():
        print(f"time per frame, one core, {name}: median {t['median_ms']:.3f} ms "
              f"({t['median_x_calibrated']:.2f}x calibrated), p99 {t['p99_ms']:.3f} ms "
              f"({t['p99_x_calibrated']:.2f}x); x authors: median {t['median_x_authors']:.2f}, "
              f"p99 {t['p99_x_authors']:.2f}")
        if "median_ms_issue_machine" in t:
            print(f"    scaled to the machine of the first release's figures (its calibrated "
                  f"pipeline {FIRST_CALIBRATED_MS[0]} / {FIRST_CALIBRATED_MS[1]} ms): median "
                  f"{t['median_ms_issue_machine']:.3f} ms, p99 {t['p99_ms_issue_machine']:.3f} ms")
    if args.json:
        from nbcore.fileio import write_json
        from nbcore.provenance import provenance

        write_json(args.json, {"accuracy": rows, "uncalibrated": unc, "timing": tm,
                               "load_average": list(os.getloadavg()),
                               "provenance": provenance(seed=args.seed)})
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Where a frame's time goes: cProfile of the radar pipeline on the timing frames of bench/radar.py.

    .venv/bin/python bench/radar_profile.py [--background self|none] [--frames 1000] [--top 25]

The pipeline (no calibration file) runs the frames of `bench/radar.py --only timing`'s
uncalibrated rows (random_scene(1600), 0.8-4 m, 5 mm bob) on one core with one BLAS thread,
first untimed (20 frames), then `--frames` timed without the profiler (the time per frame), then
profiled; the profile's functions are printed by their own time. The profiler slows the many
small calls, so its shares are a guide, not a measurement.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time

# this folder holds radar.py: keep it from shadowing the radar package
if sys.path and os.path.abspath(sys.path[0]) == os.path.dirname(os.path.abspath(__file__)):
    sys.path.pop(0)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from radar.frames import RadarParams  # noqa: E402
from radar.pipeline import AltitudePipeline  # noqa: E402
from radar.simulate import altitude_profile, random_scene, simulate_recording  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--background", choices=("self", "none"), default="self")
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})   # one core
    params = RadarParams()
    # bench/radar.py's timing frames: its _uncal_trajectory for 0.8-4 m, seed 0
    rng = np.random.default_rng([0, 16, 80])
    t, h, v = altitude_profile(rng.uniform(0.83, 3.97, 40), dwell=3.0, climb_rate=0.3,
                               frame_period=params.frame_period, wobble=0.005)
    rec = simulate_recording(params, random_scene(1600, snr_db=-5.0, multipath_db=-12.0),
                             h[:50], v[:50], t[:50], seed=7)
    pipe = AltitudePipeline(params, background=args.background)
    for f in rec.iq[:20]:
        pipe.process(f)

    def run() -> None:
        for i in range(args.frames):
            pipe.process(rec.iq[i % len(rec.iq)])

    t0 = time.perf_counter()
    run()
    per = (time.perf_counter() - t0) / args.frames
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"{args.background}: {1e3 * per:.3f} ms per frame (mean of {args.frames}, no "
          f"profiler); load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}")
    prof = cProfile.Profile()
    prof.runcall(run)
    pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Soak of the on-board loop: a simulated 24 h flight (432,000 control steps) through `fly --sim`.

    .venv/bin/python bench/soak.py                      # 24 h of flight, random radar faults
    .venv/bin/python bench/soak.py --steps 36000        # a shorter run (2 h of flight)
    .venv/bin/python bench/soak.py --watchdog 10        # watchdog latency, SIGKILL and SIGSTOP
    .venv/bin/python bench/soak.py --jitter 60          # real-time tick lateness on this PC

The soak runs `neuroblimp fly --sim --clock charged` (virtual time plus the real compute time,
so lateness and drift are real) with the paper's waypoints cycled, random radar fault bursts
(drops, floorless frames, spikes), gpiozero mock pins and the watchdog process, and samples the
loop's resident memory. It checks: RSS flat (last tenth vs the first tenth after warm-up),
no NaN in the log, no deadline drift (tick times k dt), the log complete (one row per step and
the closing summary). Results go to stdout as JSON (and `--out FILE`); BENCHMARKS.md ("Soak")
records them. Not a test: nothing here runs under pytest.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _rss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _fly(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "neuroblimp.cli", "fly", *args], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def soak(steps: int, controller: str, fault_rate: float, seed: int, folder: Path,
         watchdog_timeout: float = 5.0) -> dict:
    from hardware.flightlog import read_flight_log

    dt = 0.2
    duration = steps * dt
    cycles = int(math.ceil(duration / 300.0))
    waypoints = ",".join(["3,2,1,2.5,1.5"] * cycles)
    log = folder / "soak.csv"
    # the watchdog stays on, with a timeout a shared, loaded build machine can keep (the
    # charged virtual clock computes flat out, at normal priority; false trips of the
    # production timeout under load are measured by bench/watchdog_load.py)
    cfg = folder / "soak.toml"
    cfg.write_text(f"[watchdog]\ntimeout = {watchdog_timeout!r}\n")
    t_start = time.perf_counter()
    p = _fly("--sim", "--clock", "charged", "--controller", controller, "--log", str(log),
             "--config", str(cfg),
             "--duration", repr(duration), "--waypoints", waypoints, "--hold", "60",
             "--sim-fault-rate", repr(fault_rate), "--seed", str(seed), "--port", "-1",
             "--json")
    rss: list[tuple[float, int]] = []
    while p.poll() is None:
        kb = _rss_kb(p.pid)
        if kb:
            rss.append((time.perf_counter() - t_start, kb))
        time.sleep(2.0)
    out, err = p.communicate()
    wall = time.perf_counter() - t_start
    summary = json.loads(out) if out.strip().startswith("{") else {"stderr": err[-2000:]}
    d = read_flight_log(log)
    t = d["t"]
    k = np.arange(1, t.size + 1)
    drift = t - k * dt
    nan_cols = {c: int(np.isnan(d[c]).sum()) for c in ("t", "h_ref", "u", "servo_deg", "duty",
                                                       "loop_time_s", "h_true")}
    r = np.array([kb for _, kb in rss], dtype=float)
    n = max(len(r) // 10, 1)
    warm = r[n: 2 * n] if len(r) >= 3 * n else r[:n]
    res = {
        "steps_requested": steps, "rows": int(t.size), "exit_code": p.returncode,
        "wall_s": round(wall, 1), "steps_per_s": round(t.size / wall, 1),
        "realtime_factor": round(duration / wall, 1),
        "rss_kb_first": int(warm.max()) if warm.size else None,
        "rss_kb_last": int(r[-n:].max()) if r.size else None,
        "rss_kb_max": int(r.max()) if r.size else None,
        "rss_growth_kb": int(r[-n:].max() - warm.max()) if r.size else None,
        # ~20 (wall s, kB) samples across the run: flat, a plateau or a slope
        "rss_kb_samples": [(round(ts, 1), kb) for ts, kb in rss[:: max(len(rss) // 20, 1)]],
        "nan_cells": nan_cols,
        "altitude_valid_share": round(float((d["valid"] > 0).mean()), 4),
        "drift_max_ms": round(1e3 * float(np.max(np.abs(drift))), 3),
        "drift_last_ms": round(1e3 * float(drift[-1]), 3),
        "log_complete": bool(t.size == steps and d["summary"] is not None),
        "events": len(d["events"]),
        "summary": summary,
    }
    return res


def watchdog_latency(trials: int, controller: str, folder: Path) -> dict:
    from hardware.outputs import read_records

    # The kill and the clock reading before it must not be delayed by other jobs: this
    # process runs above the loop (SCHED_RR 10) and its watchdog (SCHED_FIFO 20) where
    # permitted; the result says which.
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(30))
        measurer = "SCHED_FIFO 30"
    except (OSError, AttributeError):
        measurer = "SCHED_OTHER (not permitted: the figures include this process's delays)"
    out: dict[str, list[float]] = {"SIGKILL": [], "SIGSTOP": []}
    for i in range(trials):
        for how in out:
            log, rec = folder / f"wd{i}{how}.csv", folder / f"wd{i}{how}.rec"
            p = _fly("--sim", "--clock", "real", "--controller", controller, "--log", str(log),
                     "--outputs", f"record:{rec}", "--waypoints", "2.0", "--hold", "600",
                     "--port", "-1")
            end = time.monotonic() + 30
            while time.monotonic() < end:
                if rec.exists() and any(r["duty1"] > 0 for r in read_records(rec)):
                    break
                time.sleep(0.05)
            time.sleep(0.05 + 0.2 * np.random.default_rng(i).random())   # any phase of a tick
            t_kill = time.monotonic()
            os.kill(p.pid, getattr(signal, how))
            zero = None
            while time.monotonic() < t_kill + 10 and zero is None:
                zero = next((r for r in read_records(rec) if r["source"] == "watchdog"
                             and r["mono"] >= t_kill), None)
                time.sleep(0.005)
            p.kill()
            p.wait()
            out[how].append(math.inf if zero is None else zero["mono"] - t_kill)
    res: dict = {how: {"trials": len(v), "mean_ms": round(1e3 * float(np.mean(v)), 1),
                       "max_ms": round(1e3 * float(np.max(v)), 1)} for how, v in out.items()}
    res["measurer"] = measurer
    return res


def jitter(seconds: float, controller: str, folder: Path) -> dict:
    log = folder / "jitter.csv"
    p = _fly("--sim", "--clock", "real", "--controller", controller, "--log", str(log),
             "--duration", repr(seconds), "--waypoints", "3,2,1,2.5,1.5", "--hold", "60",
             "--port", "-1", "--json")
    out, err = p.communicate()
    if not out.strip().startswith("{"):
        raise SystemExit(f"fly failed: {err[-1000:]}")
    s = json.loads(out)
    keys = ("ticks", "deadline_misses", "lateness_mean_ms", "lateness_p50_ms",
            "lateness_p99_ms", "lateness_max_ms", "period_jitter_rms_ms", "period_jitter_max_ms")
    return {k: s[k] for k in keys}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=432_000)
    ap.add_argument("--controller", default=str(ROOT / "examples" / "ann.json"))
    ap.add_argument("--fault-rate", type=float, default=0.002,
                    help="radar fault bursts per frame (0.002: one every 75 s on average)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--watchdog", type=int, metavar="N", help="N latency trials of each kind")
    ap.add_argument("--jitter", type=float, metavar="S", help="a real-time flight of S seconds")
    ap.add_argument("--watchdog-timeout", type=float, default=5.0,
                    help="watchdog timeout of the soak flight, s (5; production: derived, "
                    "0.45 at 5 Hz)")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--keep", help="folder for the logs (default: a temporary one)")
    args = ap.parse_args()
    folder = Path(args.keep or tempfile.mkdtemp(prefix="neuroblimp-soak-"))
    folder.mkdir(parents=True, exist_ok=True)
    if args.watchdog:
        # the SNN example drives the motors from the start (the ANN idles in the dead zone)
        res = {"watchdog_latency": watchdog_latency(args.watchdog, str(ROOT / "examples" /
                                                                       "snn.json"), folder)}
    elif args.jitter:
        res = {"jitter": jitter(args.jitter, args.controller, folder)}
    else:
        res = {"soak": soak(args.steps, args.controller, args.fault_rate, args.seed, folder,
                            args.watchdog_timeout)}
    res["machine"] = {"cpus": os.cpu_count(), "python": sys.version.split()[0]}
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

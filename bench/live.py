"""Cost and latency of the ground station (`fly --live`), side by side with a plain flight.

    .venv/bin/python bench/live.py                 # all three parts below
    .venv/bin/python bench/live.py --quick         # a smoke run (short flights)
    .venv/bin/python bench/live.py --only cost     # or: latency, real

- micro: in one process, the CPU time of the station's work per step (the loop's call, the
  pump's expand + encode) against the on-board work per tick (radar pipeline, controller).
- cost: `fly --sim --clock charged` (virtual time plus the real compute time), 10 simulated
  minutes, the SNN, without --live and with --live and two SSE clients reading everything,
  both at the same time (the same background load),
  `--reps` times. Compares the loop's deadline misses and lateness (the flight's
  own summary), the process's CPU time and peak RSS, and the station's own threads' CPU
  (its closing line).
- latency: `fly --sim --clock real --live` with the page open in headless Chromium and one
  SSE client: step-to-point latency (the loop's `wall` stamp to the moment the page drew the
  point; the same clock, one machine) and step-to-client latency.
- real: `fly --sim --clock real`, with and without --live and two clients: the lateness of
  real-time ticks on this machine.

JSON to stdout (and --out); BENCHMARKS.md ("Ground station") records it. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from live_kit import Stream, chromium, median, spawn, wait_for  # noqa: E402

SNN = str(ROOT / "examples" / "snn.json")
CLOSED = re.compile(r"ground station closed: (\d+) messages, (\d+) stream\(s\), (\d+) dropped, "
                    r"(\d+) records dropped, CPU ([\d.]+) s pump \+ ([\d.]+) s streams")


def _proc(pid: int) -> tuple[float, int] | None:
    """(CPU seconds, RSS kB) of a process."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        with open(f"/proc/{pid}/status") as fh:
            rss = next(int(ln.split()[1]) for ln in fh if ln.startswith("VmRSS:"))
        return cpu, rss
    except (OSError, StopIteration, IndexError, ValueError):
        return None


def _fly_args(log: Path, clock: str, duration: float) -> list[str]:
    return ["fly", "--sim", "--clock", clock, "--controller", SNN, "--log", str(log),
            "--force", "--no-watchdog", "--port", "-1", "--duration", repr(duration),
            "--waypoints", "3,2,1,2.5,1.5", "--hold", repr(duration / 5), "--json"]


def _watch(p: subprocess.Popen) -> dict:
    """Sample CPU and RSS until the process ends."""
    cpu, rss = 0.0, []
    while p.poll() is None:
        s = _proc(p.pid)
        if s:
            cpu = s[0]
            rss.append(s[1])
        time.sleep(0.1)
    return {"cpu_s": round(cpu, 2), "rss_kb_max": max(rss) if rss else None,
            "rss_kb_first": rss[min(5, len(rss) - 1)] if rss else None}


def _summary(out: str) -> dict:
    s = json.loads(out[out.index("{"):])
    keep = ("ticks", "deadline_misses", "skipped_ticks", "lateness_p50_ms", "lateness_p99_ms",
            "lateness_max_ms", "period_jitter_rms_ms", "exit_code")
    return {k: s[k] for k in keep}


def plain(folder: Path, clock: str, duration: float, i: int) -> dict:
    p = subprocess.Popen([sys.executable, "-m", "neuroblimp.cli",
                          *_fly_args(folder / f"plain{i}.csv", clock, duration)], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    w = _watch(p)
    out, _ = p.communicate()
    return {**_summary(out), **w}


def live(folder: Path, clock: str, duration: float, i: int, clients: int = 2) -> dict:
    p, url, port, token = spawn(*_fly_args(folder / f"live{i}.csv", clock, duration),
                                "--live", "0")
    streams = [Stream(port, "/telemetry?backlog=1") for _ in range(clients)]
    w = _watch(p)
    out = p.stdout.read()
    p.wait()
    wait_for(lambda: any(CLOSED.search(ln) for ln in p.err_lines), 5)   # type: ignore[attr-defined]
    for s in streams:
        s.close()
    m = next((CLOSED.search(ln) for ln in p.err_lines if CLOSED.search(ln)), None)  # type: ignore[attr-defined]
    res = {**_summary(out), **w,
           "steps_received": [len(s.of("step")) for s in streams]}
    if m:
        res.update(messages=int(m.group(1)), dropped_clients=int(m.group(3)),
                   dropped_records=int(m.group(4)), station_pump_cpu_s=float(m.group(5)),
                   station_streams_cpu_s=float(m.group(6)),
                   station_cpu_s=round(float(m.group(5)) + float(m.group(6)), 3))
        res["station_cpu_us_per_step"] = round(1e6 * res["station_cpu_s"] / max(res["ticks"], 1),
                                               1)
    return res


def cost(folder: Path, duration: float, reps: int, clock: str = "charged") -> dict:
    """Plain and live flights side by side, at the same time, so that both see the same load
    from the rest of the machine."""
    from concurrent.futures import ThreadPoolExecutor

    base, with_live = [], []
    for i in range(reps):
        with ThreadPoolExecutor(2) as ex:
            a = ex.submit(plain, folder, clock, duration, i)
            b = ex.submit(live, folder, clock, duration, i)
            base.append(a.result())
            with_live.append(b.result())
    return {"clock": clock, "duration_s": duration, "reps": reps, "plain": base,
            "live_2_clients": with_live,
            "extra_deadline_misses": [b["deadline_misses"] - a["deadline_misses"]
                                      for a, b in zip(base, with_live)]}


def micro(n: int = 300) -> dict:
    """CPU time (process_time, one thread) of the station's work per step against the on-board
    work per tick (the radar pipeline on the frames of a tick, the controller), in-process."""
    import numpy as np

    import backends.cpu as cpu
    import snnir
    from hardware.clock import VirtualClock
    from hardware.config import load_config
    from hardware.live.hub import clean, sse
    from hardware.live.probe import ControllerProbe, FlightTelemetry, PipelineTap
    from hardware.radar_input import build_pipeline
    from hardware.sim import SimRadar, SimWorld
    from snnir.reference import compile as ref_compile

    clock = VirtualClock()
    world = SimWorld(clock, h0=1.5)
    src = SimRadar(world, clock)
    pipe, _ = build_pipeline(load_config(None), src.params, src.background())
    frames = [src.read_frame(timeout=1.0).iq for _ in range(n)]
    net = snnir.load(ROOT / "examples" / "snn.json")
    ctrl = cpu.compile(net) if cpu.AVAILABLE else ref_compile(net)
    tap, probe = PipelineTap(pipe), ControllerProbe(net)
    tele = FlightTelemetry(None, probe, tap)
    errs = np.random.default_rng(0).uniform(-1, 1, n)
    recs = []
    t_loop = t_capture = 0.0
    for f, e in zip(frames, errs):
        t0 = time.process_time()
        tap.process(f)
        ctrl.step(e)
        t1 = time.process_time()
        recs.append({"type": "step", "t": 1.0, "wall": time.time(), "h_ref": 1.5,   # the
                     "h_true": 1.4, "altitude": 1.41, "valid": True, "u": 0.3,      # loop's
                     "servo_deg": 0.0, "duty": 0.3, "mode": "fly", "reference": "schedule",
                     "lateness_ms": 0.3, "period_ms": 200.0, "ticks": 5, "deadline_misses": 0,
                     "skipped": 0, "battery_v": None,
                     "controller": probe.capture(ctrl, float(e), True, False),
                     "radar": tap.take()})
        t_loop += t1 - t0
        t_capture += time.process_time() - t1
    t_loop /= n
    t_capture /= n
    t0 = time.process_time()
    size = sum(len(sse(i, clean(tele.expand(r)))) for i, r in enumerate(recs))
    t_pump = (time.process_time() - t0) / n
    frames_per_tick = 0.2 / 0.15
    return {"n": n, "pipeline_and_controller_us_per_frame": round(1e6 * t_loop, 1),
            "onboard_us_per_tick": round(1e6 * t_loop * frames_per_tick, 1),
            "station_loop_side_us_per_tick": round(1e6 * t_capture, 1),
            "station_pump_us_per_tick": round(1e6 * t_pump, 1),
            "station_share_of_onboard": round((t_capture + t_pump) /
                                              (t_loop * frames_per_tick), 3),
            "bytes_per_step": round(size / n)}


def latency(folder: Path, seconds: float) -> dict:
    p, url, port, token = spawn(*_fly_args(folder / "lat.csv", "real", seconds + 30),
                                "--live", "0")
    d = chromium()
    stream = Stream(port)
    try:
        d.get(url + "#token=" + token)
        time.sleep(seconds)
        lat = d.execute_script("return liveStats.latencies")
        steps = d.execute_script("return liveStats.steps")
    finally:
        d.quit()
        stream.close()
        p.kill()
        p.wait()
    client = [a - m["wall"] for m, a in zip(stream.messages, stream.arrivals)
              if m.get("type") == "step"]
    q = sorted(lat)
    return {"seconds": seconds, "page_steps": steps, "points": len(lat),
            "step_to_point_median_ms": round(1e3 * median(lat), 1),
            "step_to_point_p90_ms": round(1e3 * q[int(0.9 * (len(q) - 1))], 1),
            "step_to_point_max_ms": round(1e3 * q[-1], 1),
            "step_to_client_median_ms": round(1e3 * median(client), 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short flights (a smoke run)")
    ap.add_argument("--only", choices=("micro", "cost", "latency", "real"))
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args()
    res: dict = {"machine": {"cpus": os.cpu_count(), "load_1min": os.getloadavg()[0]}}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if a.only in (None, "micro"):
            res["micro"] = micro(100 if a.quick else 300)
        if a.only in (None, "cost"):
            res["cost"] = cost(folder, 60.0 if a.quick else 600.0, 1 if a.quick else a.reps)
        if a.only in (None, "latency"):
            res["latency"] = latency(folder, 10.0 if a.quick else 60.0)
        if a.only in (None, "real"):
            res["real"] = cost(folder, 20.0 if a.quick else 60.0, 1, clock="real")
    res["machine"]["load_1min_after"] = os.getloadavg()[0]
    text = json.dumps(res, indent=2)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")


if __name__ == "__main__":
    main()

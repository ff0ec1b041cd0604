"""False trips of the watchdog under CPU load: `fly --sim --clock real` beside CPU hogs.

    .venv/bin/python bench/watchdog_load.py --minutes 60                # the target: 0 trips
    .venv/bin/python bench/watchdog_load.py --minutes 10 --hog-nice 10  # on a shared machine
    .venv/bin/python bench/watchdog_load.py --minutes 5 --fsync-delay 0.3   # and a slow disk

Starts `--hogs-per-core` (2) CPU-bound processes per core (`while True: pass`, at nice
`--hog-nice`), then flies `neuroblimp fly --sim --clock real` with the production watchdog
(timeout derived from the loop period: 0.45 s at 5 Hz) for the whole duration, once per
variant, side by side in the same load:

- `default`: the production settings (SCHED_RR 10 for the loop and SCHED_FIFO 20 for the
  watchdog where permitted, else nice -10 / -5 where permitted);
- `unprivileged`: `loop.nice = 0`, `loop.rt_priority = 0` (what a user without root gets:
  only the flight log's threads, the garbage collector between ticks and the timeout).

A trip ends a flight (the watchdog kills the loop): it is counted and the next flight starts,
until the duration is spent. Per variant: flights, trips, trips per hour, the longest gap
between two heartbeats the loop wrote (against the timeout), tick lateness, the slowest log
fsync and garbage collection. Prints JSON (and `--out FILE`) and one Markdown row per variant
for BENCHMARKS.md ("Watchdog under load"). Not a test: nothing here runs under pytest.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

VARIANTS = {
    "default": "",
    "unprivileged": "[loop]\nnice = 0\nrt_priority = 0\n",
}


def _hog(nice: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"],
                            preexec_fn=lambda: os.nice(nice), stdin=subprocess.DEVNULL)


def _fly(folder: Path, name: str, n: int, seconds: float, config: Path,
         fsync_delay: float | None) -> tuple[subprocess.Popen, Path]:
    log = folder / f"{name}-{n}.csv"
    cycles = max(1, math.ceil(seconds / 300.0))
    args = ["fly", "--sim", "--clock", "real", "--controller", str(ROOT / "examples" / "snn.json"),
            "--config", str(config), "--log", str(log), "--duration", f"{seconds:.1f}",
            "--waypoints", ",".join(["3,2,1,2.5,1.5"] * cycles), "--hold", "60",
            "--port", "-1", "--seed", str(n), "--json"]
    prog = [sys.executable, "-m", "neuroblimp.cli"] if fsync_delay is None else \
        [sys.executable, str(ROOT / "tests" / "hardware" / "slow_fsync.py"), repr(fsync_delay)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen(prog + args, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    return p, log


def _rows(log: Path) -> int:
    if not log.exists():
        return 0
    lines = [ln for ln in log.read_text().split("\n")[:-1] if ln and not ln.startswith("#")]
    return max(len(lines) - 1, 0)


class Variant:
    def __init__(self, name: str, folder: Path, seconds: float, fsync_delay: float | None):
        self.name, self.folder, self.fsync_delay = name, folder, fsync_delay
        self.end = time.monotonic() + seconds
        self.config = folder / f"{name}.toml"
        self.config.write_text(VARIANTS[name])
        self.flights: list[dict] = []
        self.trips: list[str] = []
        self.proc: subprocess.Popen | None = None
        self.log: Path | None = None
        self.started = 0.0

    def poll(self) -> bool:
        """Start or check the current flight; False when the duration is spent."""
        if self.proc is None:
            left = self.end - time.monotonic()
            if left < 5.0:
                return False
            self.started = time.monotonic()
            self.proc, self.log = _fly(self.folder, self.name, len(self.flights), left,
                                       self.config, self.fsync_delay)
            return True
        if self.proc.poll() is None:
            return True
        out, err = self.proc.communicate()
        text = self.log.read_text() if self.log and self.log.exists() else ""
        rec = {"exit_code": self.proc.returncode,
               "wall_s": round(time.monotonic() - self.started, 1)}
        trip = next((ln for ln in text.splitlines() if "watchdog: tripped" in ln), None)
        if trip:
            self.trips.append(trip.split("tripped: ", 1)[-1])
        if out.strip().startswith("{"):
            rec["summary"] = json.loads(out)
        elif not trip:
            rec["stderr"] = err[-1000:]
        self.flights.append(rec)
        self.proc = None
        return True

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=30)

    def result(self) -> dict:
        sums = [f["summary"] for f in self.flights if "summary" in f]
        # flight time: the ticks each log holds (a tripped flight has no summary)
        rows = [_rows(self.folder / f"{self.name}-{i}.csv") for i in range(len(self.flights))]
        wall = 0.2 * sum(rows)

        def worst(key: str) -> float | None:
            vals = [s[key] for s in sums if s.get(key) is not None]
            return max(vals) if vals else None

        sched = None
        for f in self.flights:
            log = self.folder / f"{self.name}-{self.flights.index(f)}.csv"
            if log.exists():
                sched = next((ln.split("scheduling: ", 1)[1] for ln in
                              log.read_text().splitlines() if "scheduling: " in ln), sched)
        return {
            "variant": self.name, "config": VARIANTS[self.name] or "(production defaults)",
            "scheduling": sched, "flights": len(self.flights), "flown_s": round(wall, 1),
            "ticks": sum(rows),
            "trips": len(self.trips), "trips_per_hour": round(3600 * len(self.trips) / wall, 2)
            if wall else None, "trip_messages": self.trips,
            "other_failures": [f for f in self.flights if "stderr" in f],
            "watchdog_timeout_s": worst("watchdog_timeout_s"),
            "heartbeat_max_gap_ms": worst("heartbeat_max_gap_ms"),
            "heartbeat_max_gap_end_s": next((s.get("heartbeat_max_gap_end_s") for s in sums
                                             if s.get("heartbeat_max_gap_ms") ==
                                             worst("heartbeat_max_gap_ms")), None),
            "lateness_p99_ms": worst("lateness_p99_ms"),
            "lateness_max_ms": worst("lateness_max_ms"),
            "deadline_misses": sum(s.get("deadline_misses", 0) for s in sums),
            "log_fsync_max_ms": worst("log_fsync_max_ms"), "gc_max_ms": worst("gc_max_ms"),
            "log_dropped_lines": sum(s.get("log_dropped_lines", 0) for s in sums),
        }


def _ms(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f} ms"


def row(r: dict, machine: dict, args: argparse.Namespace, command: str) -> str:
    fsync = f", fsync +{args.fsync_delay:g} s" if args.fsync_delay else ""
    return (f"| {time.strftime('%Y-%m-%d')} | {machine['cpus']} CPUs, load {machine['load_start']}"
            f" -> {machine['load_end']} | `{command}` | {r['variant']} ({r['scheduling']}) | "
            f"{r['flown_s'] / 60:.1f} min, {r['ticks']} ticks | {machine['hogs']} hogs at nice "
            f"{args.hog_nice}{fsync} | **{r['trips']}** ({r['trips_per_hour']}/h) | "
            f"{_ms(r['heartbeat_max_gap_ms'])} of {1e3 * (r['watchdog_timeout_s'] or 0):.0f} | "
            f"{_ms(r['lateness_p99_ms'])} / {_ms(r['lateness_max_ms'])} | "
            f"{_ms(r['log_fsync_max_ms'])} | {_ms(r['gc_max_ms'])} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="flight time per variant (60)")
    ap.add_argument("--hogs-per-core", type=int, default=2)
    ap.add_argument("--hog-nice", type=int, default=0,
                    help="nice value of the hogs (0; 10 on a machine shared with others)")
    ap.add_argument("--variants", default="default,unprivileged",
                    help=f"comma-separated, of {', '.join(VARIANTS)}")
    ap.add_argument("--fsync-delay", type=float, help="add this many seconds to every fsync "
                    "of the flight log (tests/hardware/slow_fsync.py)")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--keep", help="folder for the flight logs (default: a temporary one)")
    args = ap.parse_args()
    names = [v for v in args.variants.split(",") if v]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variant(s) {unknown}; choose from {list(VARIANTS)}")
    folder = Path(args.keep or tempfile.mkdtemp(prefix="neuroblimp-wdload-"))
    folder.mkdir(parents=True, exist_ok=True)
    command = "python bench/watchdog_load.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    cpus = os.cpu_count() or 1
    machine = {"cpus": cpus, "python": platform.python_version(), "machine": platform.machine(),
               "load_start": round(os.getloadavg()[0], 1), "hogs": args.hogs_per_core * cpus}
    hogs = [_hog(args.hog_nice) for _ in range(machine["hogs"])]
    time.sleep(2.0)                                   # the hogs at full speed first
    variants = [Variant(n, folder, 60.0 * args.minutes, args.fsync_delay) for n in names]
    try:
        live = list(variants)
        while live:
            live = [v for v in live if v.poll()]
            time.sleep(0.5)
    finally:
        for v in variants:
            v.stop()
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait()
    machine["load_end"] = round(os.getloadavg()[0], 1)
    results = [v.result() for v in variants]
    res = {"command": command, "machine": machine, "hog_nice": args.hog_nice,
           "fsync_delay_s": args.fsync_delay, "results": results,
           "rows": [row(r, machine, args, command) for r in results]}
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    for r in res["rows"]:
        print(r, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

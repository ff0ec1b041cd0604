"""`neuroblimp log replay FLIGHT.csv --live [HOST:]PORT`: a recorded flight on the page.

The log's rows become step messages at the recorded pace (times `--speed`), its `# event`
lines events at their times, its summary the end message: the stream of `fly --live`, with
what a log holds (no spikes, no radar profile; `mode` followed from the mode-change events).
Read-only: POST /command answers 409.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path
from typing import Any

from nbcore.errors import UserError

_MODE = re.compile(r"^mode (\w+) -> (\w+)")
_NOT_META = ("event ", "summary: ")


def header_meta(path: Path) -> dict[str, str]:
    """The `# key: value` provenance lines above the column header."""
    out: dict[str, str] = {}
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            body = line[1:].strip()
            if body.startswith(_NOT_META):
                continue
            key, sep, value = body.partition(": ")
            if sep:
                out[key] = value
    return out


def steps(data: dict[str, Any]) -> list[dict[str, Any]]:
    """One step record per row, with every column of the log under its own name."""
    cols = [k for k in data if k not in ("events", "summary") and not k.startswith("__")]
    n = len(data["t"])
    rows = []
    for i in range(n):
        rec: dict[str, Any] = {"type": "step"}
        for c in cols:
            v = data[c][i]
            # text columns (radar_reason, radar_background) stay text
            rec[c] = v if isinstance(v, str) else float(v)
        if "valid" in rec:
            rec["valid"] = bool(rec["valid"] > 0)
        if "loop_time_s" in rec:
            rec["period_ms"] = 1e3 * rec["loop_time_s"]
        rows.append(rec)
    return rows


def run(args: argparse.Namespace) -> int:
    from hardware.flightlog import read_flight_log
    from hardware.live.station import start_station

    if not args.speed > 0:
        raise UserError(f"--speed must be > 0, got {args.speed}")
    if args.linger is not None and not args.linger >= 0:
        raise UserError(f"--linger must be >= 0, got {args.linger}")
    path = Path(args.log)
    data = read_flight_log(path)
    rows = steps(data)
    if not rows:
        raise UserError("the log has no rows to replay", where=str(path))
    head = header_meta(path)
    t = [r["t"] for r in rows]
    dt = (t[-1] - t[0]) / (len(t) - 1) if len(t) > 1 else None
    meta = {"source": "replay", "log": path.name, "controls": [], "kind": head.get("kind"),
            "units": [], "sim": head.get("sim") == "True", "clock": head.get("clock"),
            "dt": dt, "speed": args.speed, "log_meta": head}
    station = start_station(args, meta, commands=False)
    hub = station.hub
    events = sorted(data["events"], key=lambda e: e[0])
    mode = "teleop" if head.get("teleop") == "True" else "wait"
    k = 0
    code, over = 0, False
    try:
        wall0 = time.monotonic()
        for rec in rows:
            delay = wall0 + (rec["t"] - t[0]) / args.speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            while k < len(events) and events[k][0] <= rec["t"] + 1e-9:
                m = _MODE.match(events[k][1])
                if m:
                    mode = m.group(2)
                hub.event(*events[k])
                k += 1
            rec.update(wall=time.time(), mode=mode, replay=True)
            hub.publish(rec)
        for ev in events[k:]:
            hub.event(*ev)
        hub.end(data["summary"] or {"reason": "the log has no summary (cut short?)"})
        over = True
        if args.linger is None:
            print("neuroblimp: replay over; serving until Ctrl-C", file=sys.stderr)
            while True:
                time.sleep(3600)
        time.sleep(args.linger)
    except KeyboardInterrupt:
        code = 0 if over else 130
    finally:
        station.close()
    if args.json:
        from nbcore.console import print_json

        print_json({"log": str(path), "rows": len(rows), "events": len(events),
                    "url": station.url, "speed": args.speed, "exit_code": code})
    return code

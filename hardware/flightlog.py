"""The flight log: an append-only CSV, one line per control tick.

    # neuroblimp_version: ...            provenance, as `nbcore.fileio.write_csv` writes it
    t,h_ref,h_true,altitude,valid,u,servo_deg,duty,loop_time_s,radar_reason,radar_range_sd,radar_background
    0.200,3.0000,,,0,0.0000,0.0,0.0000,0.200012,warming_up,,cold
    # event 12.400: mode fly -> zero: radar invalid or stale for more than 0.5 s
    ...
    # summary: {"exit_code": 0, "ticks": 1500, ...}

A flight log cannot be written atomically like the project's other files (it must survive
the process): each line goes to the kernel in one `write` (flushed every line, so a SIGKILL
loses nothing the loop had logged) and the file is fsync'd at least every `fsync_interval`
seconds of wall time (a power cut loses at most that). `#` lines are the provenance header,
events and the closing summary; `nbcore.fileio.read_csv` skips them.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from nbcore.errors import UserError

COLUMNS = ("t", "h_ref", "h_true", "altitude", "valid", "u", "servo_deg", "duty",
           "loop_time_s",
           # the last radar frame before the tick (issue 16; radar.pipeline's reasons)
           "radar_reason", "radar_range_sd", "radar_background")


def _num(x: float | None, fmt: str) -> str:
    if x is None or not math.isfinite(x):
        return ""
    return format(x, fmt)


class FlightLog:
    def __init__(self, path: str | os.PathLike[str], *, meta: dict[str, Any] | None = None,
                 fsync_interval: float = 1.0, overwrite: bool = False,
                 wall: Callable[[], float] = time.monotonic,
                 columns: tuple[str, ...] = COLUMNS) -> None:
        from nbcore.provenance import provenance

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | (os.O_TRUNC if overwrite else os.O_EXCL)
        try:
            self._fd = os.open(self.path, flags, 0o644)
        except FileExistsError:
            raise UserError("flight log exists; logs are append-only, choose a new name "
                            "(or a folder: a name is made up)", where=str(self.path)) from None
        except OSError as exc:
            raise UserError(f"cannot open the flight log: {exc.strerror}",
                            where=str(self.path)) from None
        self.fsync_interval = float(fsync_interval)
        self._wall = wall
        self._last_sync = wall()
        self.lines = 0
        self.fsyncs = 0
        self.columns = columns
        head = "".join(f"# {k}: {v}\n" for k, v in provenance(**(meta or {})).items())
        self._write(head + ",".join(columns) + "\n")
        self.sync()

    def _write(self, text: str) -> None:
        data = text.encode()
        while data:
            n = os.write(self._fd, data)
            data = data[n:]
        if self._wall() - self._last_sync >= self.fsync_interval:
            self.sync()

    def sync(self) -> None:
        os.fsync(self._fd)
        self.fsyncs += 1
        self._last_sync = self._wall()

    def row(self, t: float, h_ref: float, h_true: float | None, altitude: float | None,
            valid: bool, u: float, servo_deg: float, duty: float, loop_time_s: float,
            radar_reason: str = "", radar_range_sd: float | None = None,
            radar_background: str = "") -> None:
        self._write(f"{t:.3f},{_num(h_ref, '.4f')},{_num(h_true, '.4f')},"
                    f"{_num(altitude, '.4f')},{int(bool(valid))},{u:.4f},{servo_deg:.1f},"
                    f"{duty:.4f},{loop_time_s:.6f},{radar_reason},"
                    f"{_num(radar_range_sd, '.4f')},{radar_background}\n")
        self.lines += 1

    def raw_row(self, cells: list[str]) -> None:
        self._write(",".join(cells) + "\n")
        self.lines += 1

    def event(self, t: float, text: str) -> None:
        self._write(f"# event {t:.3f}: {text}\n")

    def summary(self, info: dict[str, Any]) -> None:
        self._write(f"# summary: {json.dumps(info, allow_nan=False, sort_keys=True)}\n")

    def close(self) -> None:
        if self._fd < 0:
            return
        try:
            self.sync()
        finally:
            os.close(self._fd)
            self._fd = -1


def default_log_path(path: str | os.PathLike[str]) -> Path:
    """`--log` as given, or for a folder `flight-YYYYmmdd-HHMMSS.csv` inside it (UTC)."""
    p = Path(path)
    if p.is_dir():
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        p = p / f"flight-{stamp}.csv"
    return p


def read_flight_log(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Columns of a flight log (numpy arrays), plus `events` [(t, text)] and `summary`
    (dict or None). A last line cut short by a crash is ignored."""
    from nbcore.fileio import read_csv

    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise UserError("file not found", where=str(p)) from None
    events, summary = [], None
    for line in text.splitlines():
        if line.startswith("# event "):
            head, _, msg = line[len("# event "):].partition(": ")
            try:
                events.append((float(head), msg))
            except ValueError:
                pass
        elif line.startswith("# summary: "):
            try:
                summary = json.loads(line[len("# summary: "):])
            except ValueError:
                summary = None
    if text and not text.endswith("\n"):
        # a line cut short by SIGKILL or power loss: read what is complete
        import tempfile

        with tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False) as fh:
            fh.write(text[: text.rfind("\n") + 1])
            tmp = fh.name
        try:
            data = read_csv(tmp, required=("t",))
        finally:
            os.unlink(tmp)
    else:
        data = read_csv(p, required=("t",))
    data["events"] = events
    data["summary"] = summary
    return data

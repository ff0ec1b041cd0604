"""The flight log: an append-only CSV, one line per control tick.

    # neuroblimp_version: ...            provenance, as `nbcore.fileio.write_csv` writes it
    t,h_ref,h_true,altitude,valid,u,servo_deg,duty,loop_time_s,radar_reason,radar_range_sd,radar_background
    0.200,3.0000,,,0,0.0000,0.0,0.0000,0.200012,warming_up,,cold
    # event 12.400: mode fly -> zero: radar invalid or stale for more than 0.5 s
    ...
    # summary: {"exit_code": 0, "ticks": 1500, ...}

A flight log cannot be written atomically like the project's other files (it must survive
the process), and the loop must never wait for the disk: on an SD card one fsync can take
hundreds of milliseconds, longer than the watchdog allows between heartbeats. So the loop
only queues each line (a bounded queue, no blocking); a writer thread hands every line to the
kernel in one `write` as soon as it is queued, and a sync thread fsyncs the file every
`fsync_interval` seconds while lines keep flowing. What a crash loses:

- SIGKILL (or any death of the process): only lines still in the queue, which the writer
  empties as fast as `write(2)` returns: none or the last line in practice, and never more
  than the lines queued while one `write` was blocked (the kernel keeps what was written).
- Power loss: what was written since the last completed fsync: at most `fsync_interval` plus
  the duration of one fsync.

The header is written and fsync'd before the loop starts, and `close()` drains the queue and
fsyncs once more. A full queue (a disk stalled for `queue_size` lines, minutes at 5 Hz) drops
lines rather than stall the loop; `stats()` counts them and the summary reports it. `#` lines
are the provenance header, events and the closing summary; `nbcore.fileio.read_csv` skips
them.
"""

from __future__ import annotations

import json
import math
import os
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from nbcore.errors import UserError

COLUMNS = ("t", "h_ref", "h_true", "altitude", "valid", "u", "servo_deg", "duty",
           "loop_time_s",
           # the last radar frame before the tick (issue 16; radar.pipeline's reasons)
           "radar_reason", "radar_range_sd", "radar_background")
#: lines the loop may queue ahead of the writer before lines are dropped (about 14 min at 5 Hz)
QUEUE_SIZE = 4096


def _num(x: float | None, fmt: str) -> str:
    if x is None or not math.isfinite(x):
        return ""
    return format(x, fmt)


class FlightLog:
    """`fsync` is the function that makes the file durable (`os.fsync`; tests inject a slow
    one). All writes after the header go through the writer thread."""

    def __init__(self, path: str | os.PathLike[str], *, meta: dict[str, Any] | None = None,
                 fsync_interval: float = 1.0, overwrite: bool = False,
                 columns: tuple[str, ...] = COLUMNS,
                 fsync: Callable[[int], None] | None = None,
                 queue_size: int = QUEUE_SIZE) -> None:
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
        self._fsync = fsync or os.fsync
        self.lines = 0                 # data rows queued
        self.fsyncs = 0
        self.fsync_max_s = 0.0
        self.dropped = 0               # lines refused by a full queue
        self.write_failures = 0        # lines write(2) refused (disk full, I/O error)
        self.queued_max = 0
        self.write_error: str | None = None
        self.columns = columns
        self._written = 0              # lines the writer handed to the kernel
        self._synced = 0
        head = "".join(f"# {k}: {v}\n" for k, v in provenance(**(meta or {})).items())
        self._write_all((head + ",".join(columns) + "\n").encode())
        self._sync()
        self._queue: queue.Queue[bytes | None] = queue.Queue(maxsize=queue_size)
        self._closing = threading.Event()
        self._writer = threading.Thread(target=self._write_lines, name="flightlog-writer",
                                        daemon=True)
        self._syncer = threading.Thread(target=self._sync_periodically,
                                        name="flightlog-sync", daemon=True)
        self._writer.start()
        self._syncer.start()

    # -- the loop's side: never blocks ----------------------------------------------------

    def _write(self, text: str) -> None:
        if self._fd < 0:
            raise ValueError(f"flight log {self.path} is closed")
        try:
            self._queue.put_nowait(text.encode())
        except queue.Full:
            self.dropped += 1
            return
        self.queued_max = max(self.queued_max, self._queue.qsize())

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

    def stats(self) -> dict[str, Any]:
        """The log's own figures for the flight summary."""
        out: dict[str, Any] = {"log_fsyncs": self.fsyncs,
                               "log_fsync_max_ms": round(1e3 * self.fsync_max_s, 3),
                               "log_queued_max": self.queued_max,
                               "log_dropped_lines": self.dropped + self.write_failures}
        if self.write_error:
            out["log_write_error"] = self.write_error
        return out

    def close(self, timeout: float = 30.0) -> None:
        """Drain the queue, stop the threads, fsync and close (waits up to `timeout` s for a
        stalled disk, then closes anyway)."""
        if self._fd < 0:
            return
        try:
            self._queue.put(None, timeout=timeout)
            self._writer.join(timeout)
            self._closing.set()
            self._syncer.join(timeout)
            self._sync()
        finally:
            os.close(self._fd)
            self._fd = -1

    # -- the threads ----------------------------------------------------------------------

    def _write_all(self, data: bytes) -> None:
        while data:
            n = os.write(self._fd, data)
            data = data[n:]

    def _write_lines(self) -> None:
        while True:
            data = self._queue.get()
            if data is None:
                return
            try:
                self._write_all(data)
            except OSError as exc:           # disk full, I/O error: keep the loop flying
                self.write_error = f"{exc.__class__.__name__}: {exc.strerror}"
                self.write_failures += 1
                continue
            self._written += 1

    def _sync_periodically(self) -> None:
        while not self._closing.wait(self.fsync_interval):
            if self._written != self._synced:
                try:
                    self._sync()
                except OSError as exc:
                    self.write_error = f"fsync: {exc.strerror}"

    def _sync(self) -> None:
        written = self._written
        t0 = time.monotonic()
        self._fsync(self._fd)
        self.fsync_max_s = max(self.fsync_max_s, time.monotonic() - t0)
        self.fsyncs += 1
        self._synced = written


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

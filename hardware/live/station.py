"""`--live [HOST:]PORT`: the options, the bind address check, and one station per process.

`open_live` is what `fly` and `teleop` call: without `--live` it hands back the log and the
command port untouched and no telemetry (nothing of `http.server` is imported); with it, a
`Station` (hub + command inbox + HTTP server) whose telemetry the loop calls once a tick, whose
log tee copies events and the summary to the page, and whose inbox joins the command port.
"""

from __future__ import annotations

import argparse
import ipaddress
import secrets
import sys
import time
from typing import Any, TextIO

from nbcore.errors import UserError

DEFAULT_HOST = "127.0.0.1"


def add_arguments(p: argparse.ArgumentParser, *, required: bool = False) -> None:
    g = p.add_argument_group("ground station (--live)")
    g.add_argument("--live", metavar="[HOST:]PORT", required=required,
                   help="serve the ground-station page and its telemetry (SSE at /telemetry, "
                   "a snapshot at /status) on HOST (default 127.0.0.1: reach it through "
                   "ssh -L) and PORT (0: any free); the controls need the session token "
                   "printed at start")
    g.add_argument("--live-public", action="store_true",
                   help="allow --live on an address other than loopback (anyone who reaches "
                   "it can watch; the controls still need the token)")


def parse_bind(spec: str, allow_public: bool = False) -> tuple[str, int, bool]:
    """`PORT`, `HOST:PORT` or `[V6]:PORT` -> (host, port, public); a non-loopback host needs
    `allow_public`."""
    s = str(spec).strip()
    host, port_s = DEFAULT_HOST, s
    if s.startswith("["):
        end = s.find("]")
        if end < 0 or s[end + 1: end + 2] != ":":
            raise UserError(f"--live must be [HOST:]PORT, got {spec!r}")
        host, port_s = s[1:end], s[end + 2:]
    elif ":" in s:
        host, _, port_s = s.rpartition(":")
    try:
        port = int(port_s)
    except ValueError:
        raise UserError(f"--live must be [HOST:]PORT with a port number, got {spec!r}") \
            from None
    if not 0 <= port <= 65535:
        raise UserError(f"--live port must be 0..65535, got {port}")
    if not host:
        raise UserError(f"--live needs a host before ':', got {spec!r}")
    public = not _is_loopback(host)
    if public and not allow_public:
        raise UserError(f"--live {spec}: {host} is not a loopback address; the ground station "
                        "binds 127.0.0.1 (reach it with ssh -L), add --live-public to serve "
                        "it on the network")
    return host, port, public


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False          # a host name: it may resolve to anything


class Station:
    """The hub, the command inbox (None: read-only) and the HTTP server of one process."""

    def __init__(self, host: str, port: int, meta: dict[str, Any], *, commands: bool,
                 expand: Any = None, public: bool = False) -> None:
        from hardware.live.commands import CommandInbox
        from hardware.live.hub import TelemetryHub
        from hardware.live.server import LiveServer

        self.token = secrets.token_urlsafe(16)
        meta = {"session": secrets.token_hex(4), "started": time.time(), **meta}
        self.hub = TelemetryHub(meta, expand=expand)
        self.inbox = CommandInbox() if commands else None
        try:
            self.server = LiveServer((host, port), self.hub, self.inbox, self.token,
                                     loopback_only=not public)
        except OSError as exc:
            raise UserError(f"cannot open the ground station on {host}:{port}: "
                            f"{exc.strerror or exc}") from None
        self.host, self.port = host, int(self.server.port)
        self.hub.start()
        self.server.start()

    @property
    def where(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"{h}:{self.port}"

    @property
    def url(self) -> str:
        return f"http://{self.where}/"

    def announce(self, out: TextIO = sys.stderr) -> None:
        tunnel = f"from the ground: ssh -L {self.port}:127.0.0.1:{self.port} pi@blimp"
        if self.inbox is None:
            print(f"neuroblimp: ground station {self.url} (read-only; {tunnel})", file=out,
                  flush=True)
        else:
            print(f"neuroblimp: ground station {self.url}#token={self.token} (read-only "
                  f"without the token; {tunnel})", file=out, flush=True)

    def close(self, timeout: float = 1.0, out: TextIO = sys.stderr) -> None:
        if self.inbox is not None:
            self.inbox.close()
        self.hub.close(timeout)
        self.server.close()
        s = self.hub.status()["server"]
        print(f"neuroblimp: ground station closed: {s['seq']} messages, "
              f"{s['clients_total']} stream(s), {s['dropped_clients']} dropped, "
              f"{s['dropped_records']} records dropped, CPU {s['cpu_pump_s']:.3f} s pump + "
              f"{s['cpu_streams_s']:.3f} s streams", file=out, flush=True)


def start_station(args: argparse.Namespace, meta: dict[str, Any], *, commands: bool,
                  expand: Any = None) -> Station:
    host, port, public = parse_bind(args.live, getattr(args, "live_public", False))
    st = Station(host, port, meta, commands=commands, expand=expand, public=public)
    if public:
        print(f"neuroblimp: warning: the ground station listens on {st.where}, beyond this "
              "machine: anyone on that network can watch the flight (the controls still need "
              "the token; prefer 127.0.0.1 and ssh -L)", file=sys.stderr)
    st.announce()
    return st


class LiveFlight:
    """What `fly` and `teleop` hand the loop: the log (a tee with --live), the command source
    (the port and the page's inbox), the telemetry (None without --live)."""

    def __init__(self, log: Any, port: Any, station: Station | None = None,
                 telemetry: Any = None) -> None:
        self.log, self.port, self.station, self.telemetry = log, port, station, telemetry

    def close(self) -> None:
        if self.station is not None:
            self.station.close()


def open_live(args: argparse.Namespace, *, net: Any, radar: Any, log: Any, port: Any,
              meta: dict[str, Any], source: str = "fly") -> LiveFlight:
    """The flight's ground station, or the log and port untouched without `--live`."""
    if not getattr(args, "live", None):
        return LiveFlight(log, port)
    from hardware.command import PortGroup
    from hardware.live.probe import (
        CONTROLS_FLY,
        ControllerProbe,
        FlightTelemetry,
        PipelineTap,
        TeeLog,
    )
    from nbcore import __version__

    probe = ControllerProbe(net) if net is not None else None
    tap = PipelineTap(radar.pipeline)
    radar.pipeline = tap
    controls = list(CONTROLS_FLY) if source == "fly" else ["stop"]
    full = {"source": source, "version": __version__, "controls": controls,
            "radar": tap.meta(), **(probe.meta() if probe else {"kind": None, "units": []}),
            **meta}
    telemetry = FlightTelemetry(None, probe, tap)
    station = start_station(args, full, commands=True, expand=telemetry.expand)
    telemetry.hub = station.hub
    log.event(0.0, f"ground station {station.url} (controls need the session token)")
    return LiveFlight(TeeLog(log, telemetry), PortGroup(port, station.inbox), station, telemetry)

"""The ground station's HTTP server (stdlib `http.server`, one thread per connection).

    GET  /                  the page (static/index.html) and /static/... its assets
    GET  /telemetry         Server-Sent Events: one JSON object per control step (FORMATS.md)
    GET  /status            one JSON snapshot: meta, the last step, recent events, server stats
    GET  /auth              200 when the Authorization header carries the session token
    POST /command           one command-port line (text/plain), e.g. `setpoint 1.5`; needs
                            `Authorization: Bearer TOKEN`; answers {"ok", "reply"}

Read-only access needs nothing; commands need the token the command prints at start (compared
in constant time). The page loads nothing from other hosts (a Content-Security-Policy of
'self' says so to the browser too).
"""

from __future__ import annotations

import hmac
import json
import socket
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs

from hardware.live.hub import TelemetryHub

MIME = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
        ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml", ".md": "text/plain",
        ".txt": "text/plain; charset=utf-8"}
CSP = ("default-src 'self'; connect-src 'self'; img-src 'self' data:; style-src 'self'; "
       "script-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
MAX_BODY = 256
COMMAND_TIMEOUT_S = 3.0


def static_files() -> dict[str, Any]:
    """name -> resource of every asset under hardware/live/static (from the installed package)."""
    root = resources.files("hardware.live").joinpath("static")
    found: dict[str, Any] = {}

    def walk(d: Any, prefix: str) -> None:
        for entry in d.iterdir():
            name = prefix + entry.name
            if entry.is_dir():
                walk(entry, name + "/")
            elif not entry.name.startswith("."):
                found[name] = entry

    walk(root, "")
    return found


def loopback_host(host: str) -> bool:
    """Whether a Host header names this machine's loopback (with or without a port)."""
    import ipaddress

    h = host.strip().lower()
    if h.startswith("["):
        h = h[1:h.find("]")] if "]" in h else h[1:]
    elif h.count(":") == 1:
        h = h.partition(":")[0]
    if h in ("localhost", "localhost."):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


class LiveServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 8

    def __init__(self, address: tuple[str, int], hub: TelemetryHub, inbox: Any,
                 token: str, *, loopback_only: bool = True) -> None:
        if ":" in address[0]:
            self.address_family = socket.AF_INET6
        self.hub, self.inbox, self.token = hub, inbox, token
        self.loopback_only = loopback_only
        self.files = static_files()
        super().__init__(address, Handler)
        self.host, self.port = self.server_address[:2]
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self.serve_forever, kwargs={"poll_interval": 0.5},
                                        name="live-http", daemon=True)
        self._thread.start()

    def close(self) -> None:
        if self._thread is not None:
            self.shutdown()
            self._thread.join(2.0)
        self.server_close()


class Handler(BaseHTTPRequestHandler):
    server: LiveServer
    server_version = "neuroblimp-live"
    sys_version = ""

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the stdlib's name
        pass           # quiet: the flight's stderr is for the flight

    # -- GET ----------------------------------------------------------------------------------

    def _misdirected(self) -> bool:
        """A loopback station answers only requests addressed to a loopback name: a web page
        that rebinds its own DNS name to 127.0.0.1 gets nothing (421)."""
        if not self.server.loopback_only or loopback_host(self.headers.get("Host") or ""):
            return False
        self._json(HTTPStatus.MISDIRECTED_REQUEST,
                   {"ok": False, "reply": "error this station answers to 127.0.0.1 and "
                    "localhost only"})
        return True

    def do_GET(self) -> None:  # noqa: N802 - the stdlib's name
        if self._misdirected():
            return
        path, _, query = self.path.partition("?")
        if path == "/telemetry":
            self._telemetry(parse_qs(query))
        elif path == "/status":
            self._json(HTTPStatus.OK, self.server.hub.status())
        elif path == "/auth":
            code = self._authorized()
            self._json(code, {"ok": code == HTTPStatus.OK,
                              "controls": self.server.hub.meta.get("controls", [])})
        elif path in ("/", "/index.html"):
            self._static("index.html")
        elif path == "/favicon.ico":
            self._static("favicon.svg")
        elif path.startswith("/static/"):
            self._static(path[len("/static/"):])
        else:
            self._json(HTTPStatus.NOT_FOUND, {"ok": False, "reply": f"error no {path}"})

    def _static(self, name: str) -> None:
        res = self.server.files.get(name)
        if res is None:
            self._json(HTTPStatus.NOT_FOUND, {"ok": False, "reply": f"error no {name}"})
            return
        body = res.read_bytes()
        ext = "." + name.rsplit(".", 1)[-1] if "." in name else ".txt"
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", MIME.get(ext, "application/octet-stream"))
        self.send_header("Content-Length", str(len(body)))
        self._common_headers()
        self.end_headers()
        self.wfile.write(body)

    def _telemetry(self, query: dict[str, list[str]]) -> None:
        hub = self.server.hub
        after = self.headers.get("Last-Event-ID") or (query.get("from") or [None])[0]
        try:
            after_seq = int(after) if after is not None else None
        except ValueError:
            after_seq = None
        client = hub.attach(f"{self.client_address[0]}:{self.client_address[1]}")
        if client is None:
            self._json(HTTPStatus.SERVICE_UNAVAILABLE,
                       {"ok": False, "reply": f"error {hub.max_clients} streams already open"})
            return
        try:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "text/event-stream; charset=utf-8")
            self.send_header("X-Accel-Buffering", "no")
            self._common_headers()
            self.end_headers()
            self.connection.settimeout(hub.write_timeout)
            hub.stream(client, self.wfile.write, after=after_seq,
                       backlog=(query.get("backlog") or ["0"])[0] == "1")
        finally:
            hub.detach(client)
        self.close_connection = True

    # -- POST ---------------------------------------------------------------------------------

    def do_POST(self) -> None:  # noqa: N802
        if self._misdirected():
            return
        path = self.path.partition("?")[0]
        if path != "/command":
            self._json(HTTPStatus.NOT_FOUND, {"ok": False, "reply": f"error no {path}"})
            return
        code = self._authorized()
        if code != HTTPStatus.OK:
            why = "a session token is needed (Authorization: Bearer TOKEN)" \
                if code == HTTPStatus.UNAUTHORIZED else "wrong session token"
            self._json(code, {"ok": False, "reply": f"error {why}"})
            return
        try:
            n = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            n = -1
        if not 0 < n <= MAX_BODY:
            self._json(HTTPStatus.BAD_REQUEST if n <= 0 else HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                       {"ok": False, "reply": f"error one command line of at most {MAX_BODY} "
                        "bytes, e.g. 'setpoint 1.5'"})
            return
        line = self.rfile.read(n).decode("utf-8", "replace").strip()
        inbox = self.server.inbox
        if inbox is None:
            self._json(HTTPStatus.CONFLICT, {"ok": False, "reply": "error read-only: "
                                             f"{self.server.hub.meta.get('source', 'this')} "
                                             "takes no commands"})
            return
        reply = inbox.submit(line, COMMAND_TIMEOUT_S)
        if reply is None:
            self._json(HTTPStatus.GATEWAY_TIMEOUT,
                       {"ok": False, "reply": f"error the loop did not answer in "
                        f"{COMMAND_TIMEOUT_S:g} s"})
            return
        ok = not reply.startswith("error")
        self._json(HTTPStatus.OK if ok else HTTPStatus.BAD_REQUEST, {"ok": ok, "reply": reply})

    def _authorized(self) -> HTTPStatus:
        auth = self.headers.get("Authorization") or ""
        scheme, _, given = auth.partition(" ")
        if scheme.lower() != "bearer" or not given.strip():
            return HTTPStatus.UNAUTHORIZED
        if not hmac.compare_digest(given.strip().encode(), self.server.token.encode()):
            return HTTPStatus.FORBIDDEN
        return HTTPStatus.OK

    # -- helpers ------------------------------------------------------------------------------

    def _common_headers(self) -> None:
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("Content-Security-Policy", CSP)

    def _json(self, code: int, obj: Any) -> None:
        body = json.dumps(obj, allow_nan=False).encode()
        self.send_response(code)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self._common_headers()
        self.end_headers()
        self.wfile.write(body)

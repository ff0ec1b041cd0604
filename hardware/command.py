"""The local command port: set-point changes, stop and land over TCP on 127.0.0.1.

One command per line, one reply line each (`ok ...` or `error ...`):

    setpoint H     hold H metres (inside the safety envelope) instead of the schedule
    schedule       back to the waypoint schedule
    land           ramp the set-point down to safety.land_altitude, then motors off (exit 0)
    stop           motors off now, servo neutral, exit code 4
    status         one JSON line: mode, t, h_ref, altitude, u

    $ printf 'setpoint 1.5\\n' | nc -q1 127.0.0.1 8765

Polled by the loop at every wake-up (no thread): sockets are non-blocking, and a client that
sends nothing costs nothing. Only loopback is bound: commands from the network need SSH.
"""

from __future__ import annotations

import select
import socket
from collections.abc import Callable
from dataclasses import dataclass

from nbcore.errors import UserError


@dataclass(frozen=True)
class Command:
    name: str                     # "setpoint", "schedule", "land", "stop", "status"
    value: float | None = None


def parse(line: str) -> Command:
    """A command line -> `Command`; ValueError with the reason when it is not one."""
    parts = line.strip().split()
    if not parts:
        raise ValueError("empty command")
    name = parts[0].lower()
    if name in ("setpoint", "sp", "set"):
        if len(parts) != 2:
            raise ValueError("usage: setpoint METRES")
        try:
            value = float(parts[1])
        except ValueError:
            raise ValueError(f"not a number: {parts[1]!r}") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise ValueError(f"not a finite number: {parts[1]!r}")
        return Command("setpoint", value)
    if name in ("schedule", "land", "stop", "status"):
        if len(parts) != 1:
            raise ValueError(f"usage: {name}")
        return Command(name)
    raise ValueError(f"unknown command {parts[0]!r} (setpoint H, schedule, land, stop, status)")


def answer(text: str, handle: Callable[[Command], str]) -> str:
    """The reply line to one command line: `handle(parse(text))`, or `error ...` when the line
    is not a command or `handle` refuses it (ValueError). Every command source (this port, the
    ground station's page) goes through here."""
    try:
        cmd = parse(text)
    except ValueError as exc:
        return f"error {exc}"
    try:
        return handle(cmd)
    except ValueError as exc:
        return f"error {exc}"


class PortGroup:
    """Several command sources polled as one (the loop takes one `port`)."""

    def __init__(self, *ports: object) -> None:
        self.ports = [p for p in ports if p is not None]

    def poll(self, handle: Callable[[Command], str]) -> None:
        for p in self.ports:
            p.poll(handle)  # type: ignore[attr-defined]

    def close(self) -> None:
        for p in self.ports:
            p.close()  # type: ignore[attr-defined]


class CommandPort:
    MAX_LINE = 256
    MAX_CLIENTS = 8

    def __init__(self, port: int = 8765, host: str = "127.0.0.1") -> None:
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._srv.bind((host, port))
        except OSError as exc:
            self._srv.close()
            raise UserError(f"cannot open the command port {host}:{port}: {exc.strerror} "
                            "(another flight running? set loop.command_port)") from None
        self._srv.listen(4)
        self._srv.setblocking(False)
        self.host, self.port = self._srv.getsockname()[:2]
        self._clients: dict[socket.socket, bytes] = {}

    def poll(self, handle: Callable[[Command], str]) -> None:
        """Accept, read, and answer every complete line with `handle(command)`."""
        socks = [self._srv, *self._clients]
        try:
            ready, _, _ = select.select(socks, [], [], 0)
        except (OSError, ValueError):
            return
        for s in ready:
            if s is self._srv:
                self._accept()
                continue
            try:
                data = s.recv(1024)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if not data:
                self._drop(s)
                continue
            buf = self._clients.get(s, b"") + data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                self._answer(s, line, handle)
            if len(buf) > self.MAX_LINE:
                self._send(s, "error line too long")
                self._drop(s)
                continue
            if s in self._clients:
                self._clients[s] = buf

    def _accept(self) -> None:
        try:
            conn, _ = self._srv.accept()
        except (BlockingIOError, InterruptedError, OSError):
            return
        if len(self._clients) >= self.MAX_CLIENTS:
            conn.close()
            return
        conn.setblocking(False)
        self._clients[conn] = b""

    def _answer(self, s: socket.socket, raw: bytes, handle: Callable[[Command], str]) -> None:
        text = raw.decode("utf-8", "replace").strip()
        if text:
            self._send(s, answer(text, handle))

    def _send(self, s: socket.socket, text: str) -> None:
        try:
            s.send((text + "\n").encode())
        except OSError:
            self._drop(s)

    def _drop(self, s: socket.socket) -> None:
        self._clients.pop(s, None)
        try:
            s.close()
        except OSError:
            pass

    def close(self) -> None:
        for s in list(self._clients):
            self._drop(s)
        self._srv.close()


def send(command: str, port: int = 8765, host: str = "127.0.0.1", timeout: float = 2.0) -> str:
    """Send one command to a running flight and return its reply line (a small client)."""
    with socket.create_connection((host, port), timeout=timeout) as s:
        s.sendall(command.encode() + b"\n")
        buf = b""
        while b"\n" not in buf:
            chunk = s.recv(1024)
            if not chunk:
                break
            buf += chunk
    return buf.decode().strip()

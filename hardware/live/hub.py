"""The telemetry hub: records from the loop, encoded once, streamed to every client (SSE).

    loop thread --publish(rec)--> inbox (deque, bounded) --pump thread--> ring of SSE messages
                                                                             |
                                   each client's thread <--notify-- (condition) +--> its socket

The loop's side costs a dict, a deque append and an `Event.set`; it never waits for a client
or for the pump. When the pump falls behind (a starved Pi), the inbox drops its oldest records
(`dropped_records`). The pump turns a record into plain JSON (`expand`: the numpy arrays, the
ANN's activations, the radar profile), encodes it once and appends it to a ring of the last
`ring` messages. Clients read the ring from their own cursor: one that falls more than the ring
behind, or whose socket does not take a write for `write_timeout`, is dropped (`dropped_clients`)
and its EventSource reconnects at the live edge. Memory is bounded by the two deques.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

#: messages kept for late joiners and slow readers (5 min of steps at 5 Hz)
RING = 1500
#: records waiting for the pump before the oldest are dropped
INBOX = 512
#: SSE streams at once (each holds a thread); more are answered 503
MAX_CLIENTS = 4
#: a comment line this often keeps proxies and ssh tunnels from closing an idle stream
KEEPALIVE_S = 15.0


class Plain(list):  # type: ignore[type-arg]
    """A list already in plain JSON values (`clean` passes it through: arrays are converted in
    one numpy call rather than element by element)."""


_PLAIN_TYPES = frozenset((int, bool, str, type(None), Plain))


def clean(v: Any, nd: int = 5) -> Any:
    """`v` as plain JSON values: numpy to lists and numbers, floats rounded to `nd` decimals,
    NaN and infinities to null. (Dispatch on the exact type first: this runs for every field
    of every message.)"""
    t = type(v)
    if t is float:
        return round(v, nd) if v - v == 0 else None
    if t is dict:
        out = {}
        for k, x in v.items():
            tx = type(x)
            if tx is float:
                out[k] = round(x, nd) if x - x == 0 else None
            elif tx in _PLAIN_TYPES:
                out[k] = x
            else:
                out[k] = clean(x, nd)
        return out
    if t in _PLAIN_TYPES:
        return v
    if t is list or t is tuple:
        return [clean(x, nd) for x in v]
    if isinstance(v, float):                  # numpy float64 and other float subclasses
        return clean(float(v), nd)
    if hasattr(v, "tolist"):                  # numpy arrays and scalars
        return clean(v.tolist(), nd)
    if isinstance(v, (bool, int, str, Plain)):
        return v
    if isinstance(v, dict):
        return clean(dict(v), nd)
    if isinstance(v, (list, tuple)):
        return [clean(x, nd) for x in v]
    return str(v)


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


def sse(seq: int | None, obj: dict[str, Any]) -> bytes:
    """One Server-Sent Event: an `id:` line (the message's seq) and one `data:` line of JSON."""
    data = _ENCODER.encode(obj)
    head = f"id: {seq}\n" if seq is not None else ""
    return f"{head}data: {data}\n\n".encode()


class Client:
    def __init__(self, peer: str) -> None:
        self.peer = peer
        self.cursor = 0           # seq of the last message sent
        self.sent = 0


class TelemetryHub:
    def __init__(self, meta: dict[str, Any] | None = None, *,
                 expand: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
                 ring: int = RING, inbox: int = INBOX, max_clients: int = MAX_CLIENTS,
                 write_timeout: float = 5.0) -> None:
        self.meta = clean(dict(meta or {}))
        self.expand = expand
        self.max_clients = max_clients
        self.write_timeout = write_timeout
        self._in: deque[dict[str, Any]] = deque(maxlen=inbox)
        self._in_ready = threading.Event()
        self._ring: deque[tuple[int, bytes]] = deque(maxlen=ring)
        self._cond = threading.Condition()
        self._seq = 0
        self._closed = False
        self._clients: set[Client] = set()
        self._pump: threading.Thread | None = None
        self._pump_busy = False
        self.last: dict[str, Any] | None = None       # the last step, as sent
        self.events: deque[dict[str, Any]] = deque(maxlen=100)
        self.ended: dict[str, Any] | None = None      # the flight's summary, once it is over
        self.published = 0
        self.dropped_records = 0
        self.dropped_clients = 0
        self.clients_total = 0
        self.expand_errors = 0
        self.ring_bytes = 0
        self.cpu_pump_s = 0.0
        self.cpu_streams_s = 0.0
        self._lock = threading.Lock()                 # counters written by several threads

    # -- the loop's side (never blocks) ---------------------------------------------------

    def publish(self, rec: dict[str, Any]) -> None:
        if len(self._in) == self._in.maxlen:
            self.dropped_records += 1
        self._in.append(rec)
        self.published += 1
        self._in_ready.set()

    def event(self, t: float, text: str) -> None:
        self.publish({"type": "event", "t": t, "text": text})

    def end(self, summary: dict[str, Any]) -> None:
        self.publish({"type": "end", "summary": summary})

    # -- the pump ---------------------------------------------------------------------------

    def start(self) -> None:
        self._pump = threading.Thread(target=self._run, name="live-pump", daemon=True)
        self._pump.start()

    def _run(self) -> None:
        cpu0 = time.thread_time()
        while True:
            self._in_ready.wait(1.0)
            self._in_ready.clear()
            self._pump_busy = True
            while self._in:
                self._emit(self._in.popleft())
            self._pump_busy = False
            self.cpu_pump_s = time.thread_time() - cpu0
            if self._closed:
                return

    def _emit(self, rec: dict[str, Any]) -> None:
        try:
            if self.expand is not None and rec.get("type") == "step":
                rec = self.expand(rec)
            obj = clean(rec)
        except Exception:  # noqa: BLE001 - a bad record is dropped, never the pump
            self.expand_errors += 1
            return
        kind = obj.get("type")
        with self._cond:
            self._seq += 1
            obj["seq"] = self._seq
            msg = sse(self._seq, obj)
            if len(self._ring) == self._ring.maxlen:
                self.ring_bytes -= len(self._ring[0][1])
            self._ring.append((self._seq, msg))
            self.ring_bytes += len(msg)
            self._cond.notify_all()
        if kind == "step":
            self.last = obj
        elif kind == "event":
            self.events.append(obj)
        elif kind == "end":
            self.ended = obj.get("summary")

    # -- the clients' side -------------------------------------------------------------------

    def attach(self, peer: str = "") -> Client | None:
        """A new stream, or None when `max_clients` are streaming (or the hub is closed)."""
        with self._cond:
            if self._closed or len(self._clients) >= self.max_clients:
                return None
            c = Client(peer)
            self._clients.add(c)
            self.clients_total += 1
            return c

    def detach(self, c: Client) -> None:
        with self._cond:
            self._clients.discard(c)

    def stream(self, c: Client, write: Callable[[bytes], Any], *, after: int | None = None,
               backlog: bool = False, keepalive: float = KEEPALIVE_S) -> str:
        """Send the meta message, then every message after `after` (a Last-Event-ID still in
        the ring), the whole ring (`backlog`) or from now on, until the hub closes. Returns why
        it stopped: "closed", "lagged" or "gone" (the client's socket failed)."""
        cpu0 = time.thread_time()
        try:
            with self._cond:
                first = self._ring[0][0] if self._ring else self._seq + 1
                if after is not None:     # a reconnect: resume, or the live edge if too old
                    c.cursor = after if first - 1 <= after <= self._seq else self._seq
                elif backlog:
                    c.cursor = first - 1
                else:
                    c.cursor = self._seq
                hello = {"type": "meta", "seq": c.cursor, "edge": self._seq, **self.meta}
            try:
                write(b"retry: 1000\n" + sse(None, clean(hello)))
                while True:
                    with self._cond:
                        if not self._closed and self._seq <= c.cursor:
                            self._cond.wait(keepalive)
                        chunks, lagged = self._after(c)
                        done = self._closed and c.cursor >= self._seq
                    if lagged:
                        with self._lock:
                            self.dropped_clients += 1
                        return "lagged"
                    if chunks:
                        write(b"".join(chunks))
                        c.sent += len(chunks)
                    elif not done:
                        write(b": keepalive\n\n")
                    cpu0 = self._charge(cpu0)
                    if done:
                        return "closed"
            except OSError:       # timeout (a stalled reader), reset, broken pipe
                with self._lock:
                    self.dropped_clients += 1
                return "gone"
        finally:
            self._charge(cpu0)

    def _charge(self, cpu0: float) -> float:
        now = time.thread_time()
        with self._lock:
            self.cpu_streams_s += now - cpu0
        return now

    def _after(self, c: Client) -> tuple[list[bytes], bool]:
        """Messages after the client's cursor (called with the condition held)."""
        if not self._ring or c.cursor >= self._seq:
            return [], False
        first = self._ring[0][0]
        if c.cursor < first - 1:
            return [], True
        chunks = [m for _, m in itertools.islice(self._ring, c.cursor - first + 1, None)]
        c.cursor = self._seq
        return chunks, False

    # -- closing, snapshot ------------------------------------------------------------------

    def close(self, timeout: float = 1.0) -> None:
        """Let the pump encode what is queued and the clients read it (at most `timeout` s),
        then end every stream."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._cond:
                behind = any(c.cursor < self._seq for c in self._clients)
            if not self._in and not self._pump_busy and not behind:
                break
            time.sleep(0.01)
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._in_ready.set()
        if self._pump is not None:
            self._pump.join(timeout)

    @property
    def seq(self) -> int:
        return self._seq

    def status(self) -> dict[str, Any]:
        """The /status snapshot."""
        with self._cond:
            clients = [{"peer": c.peer, "sent": c.sent, "behind": self._seq - c.cursor}
                       for c in self._clients]
            ring = len(self._ring)
        return {
            "meta": self.meta, "last": self.last, "events": list(self.events)[-20:],
            "ended": self.ended,
            "server": {"seq": self._seq, "published": self.published,
                       "dropped_records": self.dropped_records,
                       "dropped_clients": self.dropped_clients, "clients": clients,
                       "clients_total": self.clients_total, "expand_errors": self.expand_errors,
                       "ring": ring, "ring_bytes": self.ring_bytes,
                       "cpu_pump_s": round(self.cpu_pump_s, 4),
                       "cpu_streams_s": round(self.cpu_streams_s, 4), "rss_kb": rss_kb()},
        }


def rss_kb() -> int | None:
    """This process's resident memory (Linux), for /status."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None

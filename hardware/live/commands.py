"""Commands from the page into the loop, through the command port's own code path.

The HTTP thread `submit`s a command line and waits for its reply; the loop `poll`s the inbox
at every wake-up, exactly as it polls the command port (`hardware.loop`), and answers each line
with `hardware.command.answer`: the same parsing, the same `FlightLoop.handle`, the same
replies and `# event` lines as `nc` gets. The loop never waits: a deque's `popleft` is all it
costs when nothing is queued.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from hardware.command import answer

OVER = "error the flight is over"


class _Pending:
    __slots__ = ("line", "reply", "done")

    def __init__(self, line: str) -> None:
        self.line = line
        self.reply: str | None = None
        self.done = threading.Event()


class CommandInbox:
    MAX_PENDING = 8

    def __init__(self) -> None:
        self._q: deque[_Pending] = deque()
        self._closed = False

    def submit(self, line: str, timeout: float = 3.0) -> str | None:
        """The loop's reply to `line`, or None when it did not answer within `timeout`."""
        if self._closed:
            return OVER
        if len(self._q) >= self.MAX_PENDING:
            return "error busy: too many commands waiting"
        p = _Pending(line)
        self._q.append(p)
        if not p.done.wait(timeout):
            return None
        return p.reply

    def poll(self, handle: Callable[[Any], str]) -> None:
        """Answer every queued line (the loop's thread)."""
        while self._q:
            try:
                p = self._q.popleft()
            except IndexError:
                return
            try:
                p.reply = answer(p.line, handle)
            finally:
                p.done.set()

    def close(self) -> None:
        self._closed = True
        while self._q:
            try:
                p = self._q.popleft()
            except IndexError:
                break
            p.reply = OVER
            p.done.set()

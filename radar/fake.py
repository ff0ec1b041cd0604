"""A fake Position2Go on a pseudo-terminal, for tests and demos without the sensor.

`FakePosition2Go(frames)` opens a pty pair; `port` is the slave's path, which `Position2Go`
opens like the real `/dev/ttyACM*`. A thread answers the commands of radar/PROTOCOL.md and,
under automatic trigger, sends a frame every period from `frames(n) -> iq codes`.

`faults` maps a frame number to what goes wrong with it, to drive the error paths:
  "junk"        random bytes before the frame message
  "corrupt"     the tail of the message damaged (framing error)
  "bad_length"  the length field larger than the message
  "short"       a header that promises more samples than the data holds
  "shape"       a frame of another shape than the frame format
  "partial"     the message sent in small pieces with pauses
  "truncate"    only the first half of the message, then silence for that period
  "drop"        nothing for that period
  "silence"     nothing from then on (the device hangs)
  "disconnect"  the pty closed before the frame (cable pulled)
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Callable

import numpy as np

from radar import protocol


class FakePosition2Go:
    def __init__(self, frames: Callable[[int], np.ndarray], *,
                 frame_format: protocol.FrameFormat | None = None, adc_bits: int = 12,
                 packing: str = "lsb", interleaved: bool = False,
                 faults: dict[int, str] | None = None, seed: int = 0,
                 respond: bool = True) -> None:
        self.frames = frames
        self.ff = frame_format or protocol.FrameFormat()
        self.adc_bits, self.packing, self.interleaved = adc_bits, packing, interleaved
        self.faults = dict(faults or {})
        self.respond = respond          # False: a device that never answers commands
        self._rng = np.random.default_rng(seed)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)         # no echo, no line discipline: bytes pass as they are
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._period: float | None = None
        self._next_t = 0.0
        self._n = 0
        self._silent = False
        self.commands: list[int] = []
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # -- life cycle -----------------------------------------------------------------------

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2)
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    def __enter__(self) -> FakePosition2Go:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the device -----------------------------------------------------------------------

    def _run(self) -> None:
        parser = protocol.StreamParser()
        while not self._stop.is_set():
            wait = 0.01
            if self._period and not self._silent:
                wait = max(min(self._next_t - time.monotonic(), 0.01), 0.0)
            try:
                ready, _, _ = select.select([self._master], [], [], wait)
                data = os.read(self._master, 4096) if ready else b""
            except (OSError, TypeError, ValueError):
                return
            for item in parser.feed(data):
                if isinstance(item, protocol.Message) and item.payload:
                    self._on_command(item)
            if self._period and not self._silent and time.monotonic() >= self._next_t:
                self._next_t += self._period
                self._send_frame()

    def _on_command(self, msg: protocol.Message) -> None:
        cmd = msg.payload[0]
        self.commands.append(cmd)
        if not self.respond:
            return
        ep = msg.endpoint
        if cmd == protocol.CMD_GET_FRAME_FORMAT:
            self._write(protocol.encode_message(ep, protocol.encode_frame_format(
                self.ff, protocol.CMD_GET_FRAME_FORMAT)))
            self._write(protocol.encode_status(ep, protocol.STATUS_OK))
        elif cmd == protocol.CMD_SET_FRAME_FORMAT:
            try:
                self.ff = protocol.decode_frame_format(msg.payload)
                self._write(protocol.encode_status(ep, protocol.STATUS_OK))
            except protocol.ProtocolError:
                self._write(protocol.encode_status(ep, 0x0001))
        elif cmd == protocol.CMD_AUTO_TRIGGER and len(msg.payload) == 5:
            period_us = int.from_bytes(msg.payload[1:5], "little")
            self._period = period_us * 1e-6 if period_us else None
            self._next_t = time.monotonic() + (self._period or 0.0)
            self._write(protocol.encode_status(ep, protocol.STATUS_OK))
        elif cmd == protocol.CMD_GET_FRAME:
            self._send_frame()
            self._write(protocol.encode_status(ep, protocol.STATUS_OK))
        else:
            self._write(protocol.encode_status(ep, 0x0002))   # unknown command

    def _send_frame(self) -> None:
        n = self._n
        self._n += 1
        fault = self.faults.get(n)
        if fault == "disconnect":
            self._stop.set()
            os.close(self._master)
            self._master = None
            return
        if fault in ("drop", "silence"):
            self._silent = fault == "silence"
            return
        iq = np.asarray(self.frames(n))
        if fault == "shape":
            iq = iq[:, :, : iq.shape[2] // 2]
        payload = protocol.encode_frame(iq, n, adc_bits=self.adc_bits, packing=self.packing,
                                 interleaved=self.interleaved)
        if fault == "short":
            payload = payload[:-10]
        msg = protocol.encode_message(1, payload)
        if fault == "corrupt":
            msg = msg[:-2] + b"\x00\x00"
        elif fault == "bad_length":
            msg = msg[:2] + (len(payload) + 100).to_bytes(2, "little") + msg[4:]
        elif fault == "junk":
            msg = bytes(self._rng.integers(0, 256, 37, dtype=np.uint8)) + msg
        if fault == "partial":
            for i in range(0, len(msg), 997):
                self._write(msg[i: i + 997])
                time.sleep(0.002)
        elif fault == "truncate":
            self._write(msg[: len(msg) // 2])
        else:
            self._write(msg)

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._stop.is_set():
            try:
                _, ready, _ = select.select([], [self._master], [], 0.05)
                if ready:
                    view = view[os.write(self._master, view):]
            except (OSError, TypeError, ValueError):
                return

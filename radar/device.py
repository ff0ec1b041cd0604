"""Position2Go on pyserial: commands, frame reception, recovery from bad bytes.

`Position2Go(port)` opens the USB-CDC port, reads the frame format from the device and offers
the `radar.source` interface. Frames arrive either on request (`request_frame`) or, after
`start(period)`, on the device's automatic trigger (`read_frame`).

What can go wrong on the wire and what happens:
- junk bytes, a corrupt tail or length: the parser resynchronises on the next start byte; the
  lost frame is counted in `skipped`;
- a frame whose header does not match the frame format, or whose sample data has the wrong
  length: skipped and counted;
- a partial frame followed by silence: `read_frame` returns None at its timeout and the
  fragment is dropped and counted;
- no reply to a command within `timeout`, or an error status: `RadarError`;
- the port vanishing (unplugged, EIO): `RadarDisconnected`; later calls raise it again.

The chirp parameters (f0, bandwidth, chirp time, ADC rate, PRT) have no command in the protocol
of docs/REFERENCES.md#position2go: they come from `params` (defaults: the figures there) and
travel with every frame and recording, so that a wrong figure can be corrected afterwards.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import replace

from radar import protocol
from radar.frames import Frame, RadarParams
from radar.source import SourceEnded

_MAX_GAP = 1000


class RadarError(SourceEnded):
    """The radar did not do what was asked (no reply, error status)."""


class RadarDisconnected(RadarError):
    """The serial port is gone."""


class Position2Go:
    def __init__(self, port: str, *, params: RadarParams | None = None, packing: str = "lsb",
                 endpoint: int = protocol.DEFAULT_ENDPOINT, timeout: float = 1.0,
                 configure: protocol.FrameFormat | None = None) -> None:
        import serial  # pyserial: a core dependency, imported here to keep `--help` fast

        if packing not in protocol.PACKINGS:
            raise RadarError(f"unknown packing {packing!r} (choose from "
                             f"{', '.join(protocol.PACKINGS)})")
        self.port, self.packing, self.endpoint, self.timeout = port, packing, endpoint, timeout
        self._serial_exc = (serial.SerialException, OSError)
        try:
            self._ser = serial.Serial(port, baudrate=921600, timeout=0.02, write_timeout=timeout)
        except self._serial_exc as exc:
            raise RadarDisconnected(f"cannot open radar port {port}: {exc}") from None
        self._parser = protocol.StreamParser()
        self._frames: deque[protocol.Message] = deque()
        self._replies: deque[protocol.Message | protocol.Status] = deque()
        self._closed = False
        self._gone: str | None = None
        self.skipped = 0              # frames lost: undecodable, or missing from the numbering
        self._unaccounted = 0         # undecodable frames not yet matched to a numbering gap
        self._last_number: int | None = None
        self._t0 = time.monotonic()
        params = params or RadarParams()
        if configure is not None:
            self.set_frame_format(configure)
        ff = self.get_frame_format()
        if ff.signal != protocol.SIGNAL_IQ:
            raise RadarError(f"device sends data format {ff.signal}; the pipeline needs "
                             f"complex I/Q ({protocol.SIGNAL_IQ})")
        self.frame_format = ff
        self.params = replace(params, n_rx=ff.n_rx, n_chirps=ff.chirps, n_samples=ff.samples)
        self._parser.max_payload = protocol.FRAME_HEADER_SIZE + protocol.packed_size(
            ff.n_rx * ff.chirps * ff.samples * 2, 16, "u16le")

    # -- commands -------------------------------------------------------------------------

    def get_frame_format(self) -> protocol.FrameFormat:
        msg = self._command(protocol.cmd_get_frame_format(),
                            want_message=protocol.CMD_GET_FRAME_FORMAT)
        try:
            return protocol.decode_frame_format(msg.payload)
        except protocol.ProtocolError as exc:
            raise RadarError(f"bad frame format reply: {exc}") from None

    def set_frame_format(self, ff: protocol.FrameFormat) -> None:
        self._command(protocol.encode_frame_format(ff))

    def start(self, period: float | None = None) -> None:
        """Automatic trigger: one frame every `period` s (default: params.frame_period)."""
        self._command(protocol.cmd_auto_trigger(period if period is not None else
                                         self.params.frame_period))

    def stop(self) -> None:
        self._command(protocol.cmd_auto_trigger(0.0))

    def request_frame(self, timeout: float | None = None) -> Frame | None:
        """Ask for one frame (get frame data) and wait for it."""
        self._write(protocol.encode_message(self.endpoint, protocol.cmd_get_frame(True)))
        return self.read_frame(timeout)

    # -- the source interface -------------------------------------------------------------

    def read_frame(self, timeout: float | None = None) -> Frame | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            while self._frames:
                frame = self._decode(self._frames.popleft())
                if frame is not None:
                    return frame
            if deadline is not None and time.monotonic() >= deadline:
                # a fragment will never complete; the numbering gap counts its frame
                self._parser.discard_pending()
                return None
            self._pump()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._gone is None:
                self._write(protocol.encode_message(self.endpoint, protocol.cmd_auto_trigger(0.0)))
        except RadarError:
            pass
        try:
            self._ser.close()
        except self._serial_exc:
            pass

    def __enter__(self) -> Position2Go:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals ------------------------------------------------------------------------

    def _decode(self, msg: protocol.Message) -> Frame | None:
        try:
            head, iq = protocol.decode_frame(msg.payload, self.packing)
        except protocol.ProtocolError:
            self.skipped += 1
            self._unaccounted += 1
            return None
        p = self.params
        if (head.rx, head.chirps, head.samples) != (p.n_rx, p.n_chirps, p.n_samples) or \
                head.data_format != protocol.SIGNAL_IQ:
            self.skipped += 1
            self._unaccounted += 1
            return None
        if self._last_number is not None:
            gap = head.frame_number - self._last_number - 1
            # frames lost in transit show as a gap; a jump (device reset) is not counted
            if 0 <= gap <= _MAX_GAP:
                self.skipped += max(gap - self._unaccounted, 0)
        self._unaccounted = 0
        self._last_number = head.frame_number
        return Frame(iq, time.monotonic() - self._t0, head.frame_number)

    def _pump(self) -> None:
        """Read what the port has (waits at most the serial timeout) and sort it."""
        if self._gone is not None:
            raise RadarDisconnected(self._gone)
        if self._closed:
            raise RadarError("radar port is closed")
        try:
            data = self._ser.read(max(self._ser.in_waiting, 1))
        except self._serial_exc as exc:
            self._gone = f"radar disconnected ({self.port}): {exc}"
            raise RadarDisconnected(self._gone) from None
        if not data:
            return
        for item in self._parser.feed(data):
            if isinstance(item, protocol.Message) and \
                    item.payload[:1] == bytes([protocol.CMD_GET_FRAME]):
                self._frames.append(item)
            else:
                self._replies.append(item)

    def _write(self, data: bytes) -> None:
        if self._gone is not None:
            raise RadarDisconnected(self._gone)
        try:
            self._ser.write(data)
            self._ser.flush()
        except self._serial_exc as exc:
            self._gone = f"radar disconnected ({self.port}): {exc}"
            raise RadarDisconnected(self._gone) from None

    def _command(self, payload: bytes, want_message: int | None = None) -> protocol.Message | None:
        """Send a command; wait for its status (and its reply message when one is due)."""
        self._replies.clear()
        self._write(protocol.encode_message(self.endpoint, payload))
        deadline = time.monotonic() + self.timeout
        reply: protocol.Message | None = None
        while time.monotonic() < deadline:
            self._pump()
            while self._replies:
                item = self._replies.popleft()
                if isinstance(item, protocol.Status):
                    if item.code != protocol.STATUS_OK:
                        raise RadarError(f"radar refused command 0x{payload[0]:02x}: "
                                         f"status 0x{item.code:04x}")
                    if want_message is None or reply is not None:
                        return reply
                elif want_message is not None and item.payload[:1] == bytes([want_message]):
                    reply = item
        raise RadarError(f"no reply from the radar to command 0x{payload[0]:02x} within "
                         f"{self.timeout:g} s ({self.port})")

"""Position2Go USB-CDC framing, commands and frame payloads (numpy only; PROTOCOL.md).

Written from the description in docs/REFERENCES.md#position2go; what it leaves open (the frame
header's field widths as used here, the endpoint number, the sample bit packing) is an
assumption stated in radar/PROTOCOL.md and kept a parameter, so the real device can be matched
without new code.

    message: 0x5A, endpoint, len_lo, len_hi, payload[len], 0xDB, 0xE0
    status:  0x5B, endpoint, status_lo, status_hi

`StreamParser` turns a byte stream into `Message`/`Status` objects, resynchronising after junk
and counting what it had to throw away; it never raises on bad bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from nbcore.errors import UserError

MSG_START = 0x5A
STATUS_START = 0x5B
TAIL = b"\xdb\xe0"

CMD_GET_FRAME = 0x01
CMD_AUTO_TRIGGER = 0x02
CMD_GET_FRAME_FORMAT = 0x40
CMD_SET_FRAME_FORMAT = 0x41

DEFAULT_ENDPOINT = 1
STATUS_OK = 0x0000

SIGNAL_I = 0        # data format: I only
SIGNAL_Q = 1        # Q only
SIGNAL_IQ = 2       # complex I and Q

PACKINGS = ("lsb", "msb", "u16le")

# command byte, frame number, chirps, rx count, samples, rx mask, data format, ADC bits, interleaved
_FRAME_HEADER = struct.Struct("<BIIBIBBBB")
FRAME_HEADER_SIZE = _FRAME_HEADER.size
_FORMAT = struct.Struct("<BIIBB")   # command byte, samples per chirp, chirps, rx mask, signal


class ProtocolError(UserError):
    """A payload that does not decode: the frame is skipped and counted."""


@dataclass(frozen=True)
class Message:
    endpoint: int
    payload: bytes


@dataclass(frozen=True)
class Status:
    endpoint: int
    code: int


@dataclass(frozen=True)
class FrameFormat:
    samples: int = 64
    chirps: int = 16
    rx_mask: int = 0b11
    signal: int = SIGNAL_IQ

    @property
    def n_rx(self) -> int:
        return bin(self.rx_mask).count("1")


@dataclass(frozen=True)
class FrameHeader:
    frame_number: int
    chirps: int
    rx: int
    samples: int
    rx_mask: int
    data_format: int
    adc_bits: int
    interleaved: bool


def encode_message(endpoint: int, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds the 16-bit length field")
    return bytes([MSG_START, endpoint & 0xFF]) + struct.pack("<H", len(payload)) + \
        bytes(payload) + TAIL


def encode_status(endpoint: int, code: int) -> bytes:
    return bytes([STATUS_START, endpoint & 0xFF]) + struct.pack("<H", code & 0xFFFF)


def cmd_get_frame(wait: bool = True) -> bytes:
    return bytes([CMD_GET_FRAME, int(wait)])


def cmd_auto_trigger(period_s: float) -> bytes:
    """Start periodic frames every `period_s` (0 stops them); the period travels in us."""
    return bytes([CMD_AUTO_TRIGGER]) + struct.pack("<I", int(round(period_s * 1e6)))


def cmd_get_frame_format() -> bytes:
    return bytes([CMD_GET_FRAME_FORMAT])


def encode_frame_format(ff: FrameFormat, command: int = CMD_SET_FRAME_FORMAT) -> bytes:
    return _FORMAT.pack(command, ff.samples, ff.chirps, ff.rx_mask, ff.signal)


def decode_frame_format(payload: bytes) -> FrameFormat:
    if len(payload) != _FORMAT.size:
        raise ProtocolError(f"frame format payload has {len(payload)} bytes, "
                            f"expected {_FORMAT.size}")
    _, samples, chirps, rx_mask, signal = _FORMAT.unpack(payload)
    return FrameFormat(samples, chirps, rx_mask, signal)


class StreamParser:
    """Bytes in, messages out. Junk before a start byte and messages with a bad tail or an
    impossible length are dropped and counted (`junk_bytes`, `bad_messages`)."""

    def __init__(self, max_payload: int = 0xFFFF) -> None:
        self.max_payload = max_payload
        self._buf = bytearray()
        self.junk_bytes = 0
        self.bad_messages = 0

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a message."""
        return len(self._buf)

    def discard_pending(self) -> None:
        """Give up on a half-received message (after a timeout): it counts as bad."""
        if self._buf:
            self.bad_messages += 1
            self._buf.clear()

    def feed(self, data: bytes) -> list[Message | Status]:
        self._buf += data
        out: list[Message | Status] = []
        buf = self._buf
        while buf:
            if buf[0] not in (MSG_START, STATUS_START):
                i = _next_start(buf, 1)
                self.junk_bytes += i
                del buf[:i]
                continue
            if buf[0] == STATUS_START:
                if len(buf) < 4:
                    break
                out.append(Status(buf[1], buf[2] | buf[3] << 8))
                del buf[:4]
                continue
            if len(buf) < 4:
                break
            n = buf[2] | buf[3] << 8
            if n > self.max_payload:
                self.bad_messages += 1
                del buf[:1]
                continue
            if len(buf) < 6 + n:
                break
            if buf[4 + n: 6 + n] != TAIL:
                # a corrupt byte or length: resynchronise on the next start byte
                self.bad_messages += 1
                del buf[:1]
                continue
            out.append(Message(buf[1], bytes(buf[4: 4 + n])))
            del buf[: 6 + n]
        return out


def _next_start(buf: bytearray, start: int) -> int:
    idx = [i for i in (buf.find(MSG_START, start), buf.find(STATUS_START, start)) if i >= 0]
    return min(idx) if idx else len(buf)


# -- sample packing -------------------------------------------------------------------------

def packed_size(count: int, bits: int, packing: str) -> int:
    if packing == "u16le":
        return 2 * count
    return (count * bits + 7) // 8


def unpack_samples(data: bytes, count: int, bits: int, packing: str = "lsb") -> np.ndarray:
    """`count` unsigned `bits`-bit codes from `data` (layouts in PROTOCOL.md)."""
    if packing not in PACKINGS:
        raise ProtocolError(f"unknown packing {packing!r} (choose from {', '.join(PACKINGS)})")
    if not 1 <= bits <= 16:
        raise ProtocolError(f"ADC resolution of {bits} bits is not supported (1..16)")
    need = packed_size(count, bits, packing)
    if len(data) != need:
        raise ProtocolError(f"sample data has {len(data)} bytes, {count} samples of {bits} "
                            f"bits ({packing}) need {need}")
    raw = np.frombuffer(data, dtype=np.uint8)
    if packing == "u16le":
        return (raw.view("<u2") & ((1 << bits) - 1)).astype(np.int32)
    order = "little" if packing == "lsb" else "big"
    b = np.unpackbits(raw, bitorder=order)[: count * bits].reshape(count, bits)
    w = 1 << np.arange(bits) if packing == "lsb" else 1 << np.arange(bits)[::-1]
    return (b.astype(np.int32) @ w.astype(np.int32)).astype(np.int32)


def pack_samples(codes: np.ndarray, bits: int, packing: str = "lsb") -> bytes:
    """Inverse of `unpack_samples` (used by the fake device and the tests)."""
    codes = np.asarray(codes, dtype=np.int64).ravel()
    if codes.size and (codes.min() < 0 or codes.max() >= 1 << bits):
        raise ProtocolError(f"codes outside 0..{(1 << bits) - 1}")
    if packing == "u16le":
        return codes.astype("<u2").tobytes()
    shifts = np.arange(bits) if packing == "lsb" else np.arange(bits)[::-1]
    b = ((codes[:, None] >> shifts[None, :]) & 1).astype(np.uint8).ravel()
    return np.packbits(b, bitorder="little" if packing == "lsb" else "big").tobytes()


# -- frame payloads -------------------------------------------------------------------------

def encode_frame(iq_codes: np.ndarray, frame_number: int, *, adc_bits: int = 12,
                 packing: str = "lsb", interleaved: bool = False, rx_mask: int | None = None,
                 signal: int = SIGNAL_IQ) -> bytes:
    """Frame-data payload from signed codes (rx, chirps, samples) complex (mid-scale removed)."""
    n_rx, n_chirps, n_samples = iq_codes.shape
    half = 1 << (adc_bits - 1)
    i = np.round(iq_codes.real).astype(np.int64) + half
    q = np.round(iq_codes.imag).astype(np.int64) + half
    parts = {SIGNAL_I: [i], SIGNAL_Q: [q], SIGNAL_IQ: [i, q]}[signal]
    a = np.stack(parts, axis=2)                          # (rx, chirps, parts, samples)
    a = a.transpose(1, 0, 2, 3)                           # (chirps, rx, parts, samples)
    if interleaved:
        a = a.transpose(0, 3, 1, 2)                       # (chirps, samples, rx, parts)
    mask = rx_mask if rx_mask is not None else (1 << n_rx) - 1
    head = _FRAME_HEADER.pack(CMD_GET_FRAME, frame_number, n_chirps, n_rx, n_samples, mask,
                              signal, adc_bits, int(interleaved))
    return head + pack_samples(a, adc_bits, packing)


def decode_frame(payload: bytes, packing: str = "lsb") -> tuple[FrameHeader, np.ndarray]:
    """Header and signed complex64 codes (rx, chirps, samples) of a frame-data payload."""
    if len(payload) < FRAME_HEADER_SIZE:
        raise ProtocolError(f"frame payload of {len(payload)} bytes is shorter than its "
                            f"{FRAME_HEADER_SIZE}-byte header")
    cmd, num, chirps, rx, samples, mask, fmt, bits, inter = \
        _FRAME_HEADER.unpack_from(payload)
    if cmd != CMD_GET_FRAME:
        raise ProtocolError(f"not a frame payload (command 0x{cmd:02x})")
    if fmt not in (SIGNAL_I, SIGNAL_Q, SIGNAL_IQ):
        raise ProtocolError(f"unknown data format {fmt}")
    if not (1 <= chirps <= 4096 and 1 <= rx <= 8 and 1 <= samples <= 4096):
        raise ProtocolError(f"implausible frame shape chirps={chirps} rx={rx} "
                            f"samples={samples}")
    if bin(mask).count("1") != rx:
        raise ProtocolError(f"rx mask 0b{mask:b} does not match rx count {rx}")
    head = FrameHeader(num, chirps, rx, samples, mask, fmt, bits, bool(inter))
    n_parts = 2 if fmt == SIGNAL_IQ else 1
    count = chirps * rx * n_parts * samples
    codes = unpack_samples(payload[FRAME_HEADER_SIZE:], count, bits, packing)
    codes = codes.astype(np.float32) - (1 << (bits - 1))
    if inter:
        a = codes.reshape(chirps, samples, rx, n_parts).transpose(0, 2, 3, 1)
    else:
        a = codes.reshape(chirps, rx, n_parts, samples)
    a = a.transpose(1, 0, 2, 3)                           # (rx, chirps, parts, samples)
    if fmt == SIGNAL_IQ:
        iq = a[:, :, 0, :] + 1j * a[:, :, 1, :]
    elif fmt == SIGNAL_I:
        iq = a[:, :, 0, :] + 0j
    else:
        iq = 1j * a[:, :, 0, :]
    return head, iq.astype(np.complex64)

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from radar import protocol as P


def test_message_and_status_reference_bytes():
    assert P.encode_message(1, bytes([0x40])) == bytes([0x5A, 0x01, 0x01, 0x00, 0x40,
                                                         0xDB, 0xE0])
    assert P.encode_status(1, 0x0102) == bytes([0x5B, 0x01, 0x02, 0x01])
    assert P.cmd_auto_trigger(0.150) == bytes([0x02, 0xF0, 0x49, 0x02, 0x00])   # 150000 us
    assert P.encode_frame_format(P.FrameFormat(64, 16, 3, 2)) == bytes(
        [0x41, 64, 0, 0, 0, 16, 0, 0, 0, 0x03, 0x02])


def test_12_bit_packings_reference_bytes():
    codes = np.array([0x123, 0x456])
    assert P.pack_samples(codes, 12, "lsb") == bytes([0x23, 0x61, 0x45])
    assert P.pack_samples(codes, 12, "msb") == bytes([0x12, 0x34, 0x56])
    assert P.pack_samples(codes, 12, "u16le") == bytes([0x23, 0x01, 0x56, 0x04])
    for packing, data in (("lsb", b"\x23\x61\x45"), ("msb", b"\x12\x34\x56"),
                          ("u16le", b"\x23\x01\x56\x04")):
        assert P.unpack_samples(data, 2, 12, packing).tolist() == [0x123, 0x456]


def test_frame_payload_reference_bytes():
    # 1 RX, 1 chirp, 2 samples, complex, 12 bit, not interleaved:
    # per chirp [RX1 I | RX1 Q] = I0 I1 Q0 Q1, codes = value + 2048
    payload = bytes([0x01,                   # frame data
                     0x07, 0, 0, 0,          # frame number 7
                     0x01, 0, 0, 0,          # chirps
                     0x01,                   # rx count
                     0x02, 0, 0, 0,          # samples per chirp
                     0x01, 0x02, 12, 0x00])  # rx mask, I and Q, 12 bit, not interleaved
    # I0=0x801 (+1), I1=0x7FF (-1), Q0=0x810 (+16), Q1=0x800 (0)
    payload += bytes([0x01, 0xF8, 0x7F, 0x10, 0x08, 0x80])
    head, iq = P.decode_frame(payload, "lsb")
    assert (head.frame_number, head.chirps, head.rx, head.samples) == (7, 1, 1, 2)
    assert iq.shape == (1, 1, 2)
    assert iq[0, 0].tolist() == [1 + 16j, -1 + 0j]
    assert P.encode_frame(iq, 7) == payload


@settings(max_examples=40, deadline=None)
@given(bits=st.integers(1, 16), n=st.integers(1, 50), packing=st.sampled_from(P.PACKINGS),
       seed=st.integers(0, 2**31))
def test_pack_unpack_roundtrip(bits, n, packing, seed):
    codes = np.random.default_rng(seed).integers(0, 1 << bits, n)
    data = P.pack_samples(codes, bits, packing)
    assert len(data) == P.packed_size(n, bits, packing)
    assert P.unpack_samples(data, n, bits, packing).tolist() == codes.tolist()


@settings(max_examples=30, deadline=None)
@given(interleaved=st.booleans(), packing=st.sampled_from(P.PACKINGS),
       shape=st.tuples(st.integers(1, 3), st.integers(1, 4), st.integers(1, 8)))
def test_frame_roundtrip(interleaved, packing, shape):
    rng = np.random.default_rng(0)
    iq = (rng.integers(-2048, 2048, shape) + 1j * rng.integers(-2048, 2048, shape))
    payload = P.encode_frame(iq, 3, packing=packing, interleaved=interleaved)
    head, out = P.decode_frame(payload, packing)
    assert head.interleaved == interleaved
    np.testing.assert_array_equal(out, iq.astype(np.complex64))


def test_wrong_length_and_bad_header_raise_protocol_error():
    payload = P.encode_frame(np.zeros((2, 2, 4), complex), 0)
    with pytest.raises(P.ProtocolError, match="bytes"):
        P.decode_frame(payload[:-1])
    with pytest.raises(P.ProtocolError):
        P.decode_frame(payload[:5])
    bad_mask = bytearray(payload)
    bad_mask[14] = 0b111
    with pytest.raises(P.ProtocolError, match="mask"):
        P.decode_frame(bytes(bad_mask))


@settings(max_examples=50, deadline=None)
@given(cuts=st.lists(st.integers(0, 200), max_size=6), junk=st.binary(max_size=20))
def test_parser_resynchronises_across_arbitrary_splits(cuts, junk):
    junk = bytes(b for b in junk if b not in (P.MSG_START, P.STATUS_START))
    stream = (junk + P.encode_message(1, b"\x40abc") + P.encode_status(1, 0)
              + junk + P.encode_message(2, bytes(range(100))))
    parser = P.StreamParser()
    out, prev = [], 0
    for c in sorted(set(min(c, len(stream)) for c in cuts)) + [len(stream)]:
        out += parser.feed(stream[prev:c])
        prev = c
    assert out == [P.Message(1, b"\x40abc"), P.Status(1, 0), P.Message(2, bytes(range(100)))]
    assert parser.junk_bytes == 2 * len(junk)


def test_parser_drops_corrupt_tail_and_keeps_the_next_message():
    bad = P.encode_message(1, b"\x01xyz")[:-1] + b"\x00"
    parser = P.StreamParser()
    out = parser.feed(bad + P.encode_message(1, b"\x40"))
    assert out == [P.Message(1, b"\x40")] and parser.bad_messages >= 1

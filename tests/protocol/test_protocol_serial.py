"""Serial framing: COBS packets with id, length, data and CRC-16, resynchronising on garbage."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_protocol import (
    Frame,
    FramingError,
    RangeError,
    SerialCounts,
    SerialDecoder,
    decode_serial,
    encode_serial,
)
from firmware_protocol.files import SPEC_PATH
from firmware_protocol.serial_framing import (
    MAX_ENCODED_LENGTH,
    cobs_decode,
    cobs_encode,
    crc16_ccitt_false,
)

frames = st.builds(Frame, st.integers(0, 0x7FF), st.binary(max_size=8))


def test_crc16_is_ccitt_false() -> None:
    assert crc16_ccitt_false(b"123456789") == 0x29B1


@given(st.binary(max_size=700))
def test_cobs_removes_every_zero_and_is_undone_by_decoding(data: bytes) -> None:
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data


@given(frames)
def test_every_frame_survives_the_serial_link(frame: Frame) -> None:
    wire = encode_serial(frame)
    assert wire.endswith(b"\x00") and 0 not in wire[:-1]
    assert len(wire) - 1 <= MAX_ENCODED_LENGTH
    assert decode_serial(wire[:-1]) == frame


@given(st.lists(frames, max_size=20), st.data())
def test_decoder_returns_every_frame_whatever_the_chunking(
    sent: list[Frame], data: st.DataObject
) -> None:
    stream = b"".join(encode_serial(frame) for frame in sent)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=10)))
    decoder = SerialDecoder()
    received: list[Frame] = []
    for start, end in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        received += decoder.feed(stream[start:end])
    assert received == sent
    assert decoder.counts == SerialCounts(frames=len(sent))


@given(st.binary(max_size=60), frames)
def test_decoder_resynchronises_after_garbage_and_a_delimiter(garbage: bytes, frame: Frame) -> None:
    decoder = SerialDecoder()
    received = decoder.feed(garbage + b"\x00" + encode_serial(frame))
    assert received[-1] == frame
    assert decoder.counts.dropped_bytes <= len(garbage)


def test_decoder_counts_dropped_packets_by_kind() -> None:
    decoder = SerialDecoder()
    good = encode_serial(Frame(0x002, b"\x01\x02"))
    bad_crc = bytearray(good)
    bad_crc[3] ^= 0x10
    stream = (
        b"\x07\x01\x00"  # COBS block that runs past its packet
        + b"\x02\x01\x00"  # too short to be a packet
        + bytes(bad_crc)
        + b"\x55" * 40
        + b"\x00"  # longer than any packet
        + b"\x00\x00"  # idle delimiters cost nothing
        + good
    )
    assert decoder.feed(stream) == [Frame(0x002, b"\x01\x02")]
    counts = decoder.counts
    assert (counts.cobs, counts.length, counts.crc, counts.overlong) == (1, 1, 1, 1)
    assert counts.frames == 1
    assert counts.dropped_packets == 4
    assert counts.dropped_bytes == 2 + 2 + (len(good) - 1) + 40


def _packet(arbitration_id: int, length: int, data: bytes) -> bytes:
    body = bytes((arbitration_id & 0xFF, arbitration_id >> 8, length)) + data
    crc = crc16_ccitt_false(body)
    return cobs_encode(body + bytes((crc & 0xFF, crc >> 8)))


def test_a_packet_with_a_good_crc_but_a_bad_identifier_or_length_is_refused() -> None:
    with pytest.raises(FramingError) as raised:
        decode_serial(_packet(0x800, 1, b"\x01"))
    assert raised.value.kind == "id"
    with pytest.raises(FramingError) as raised:
        decode_serial(_packet(0x001, 3, b"\x01"))
    assert raised.value.kind == "length"
    with pytest.raises(FramingError) as raised:
        decode_serial(_packet(0x001, 9, bytes(9)))
    assert raised.value.kind == "length"


@pytest.mark.parametrize("frame", [Frame(0x800, b""), Frame(-1, b""), Frame(1, bytes(9))])
def test_encoding_a_frame_the_link_cannot_carry_raises_range_error(frame: Frame) -> None:
    with pytest.raises(RangeError):
        encode_serial(frame)


def test_decoder_counts_a_dropped_packet_by_the_first_check_it_fails_as_protocol_md_says() -> None:
    body = bytes((0x41, 0x00, 2, 0x11, 0x22))
    crc = crc16_ccitt_false(body)
    length_corrupted = cobs_encode(bytes((0x41, 0x00, 3, 0x11, 0x22, crc & 0xFF, crc >> 8)))
    bad_id_and_length = _packet(0x800, 3, b"\x01")  # good CRC: the length is checked first
    decoder = SerialDecoder()
    assert decoder.feed(b"\x00" + length_corrupted + b"\x00" + bad_id_and_length + b"\x00") == []
    assert decoder.counts == SerialCounts(
        dropped_bytes=len(length_corrupted) + len(bad_id_and_length), crc=1, length=1
    )
    spec = " ".join(SPEC_PATH.read_text(encoding="utf-8").split())
    assert "counts by the first check that fails, in this order" in spec
    assert "every byte of a dropped run, its 0x00 delimiter not included" in spec

"""100k random CAN frames and serial byte streams give typed protocol errors, nothing else."""

from __future__ import annotations

import contextlib
import math
import random

import pytest

from firmware_protocol import (
    E2EChecker,
    Encoder,
    Frame,
    ParamRequest,
    ProtocolError,
    RangeError,
    SerialDecoder,
    Torque,
    decode,
    decode_serial,
    encode_serial,
    encoder_checker,
    torque_checker,
)
from firmware_protocol.e2e import protect
from firmware_protocol.ids import message_of_id
from firmware_protocol.messages import MESSAGE_LENGTHS, is_protocol_id

CASES = 100_000
LENGTHS = {i: MESSAGE_LENGTHS[message_of_id(i)] for i in range(0x800) if is_protocol_id(i)}
PROTOCOL_IDS = sorted(LENGTHS)


def _random_frame(rng: random.Random) -> Frame:
    """Mostly protocol ids with their length, half of them with a good E2E CRC."""
    arbitration_id = rng.choice(PROTOCOL_IDS) if rng.random() < 0.8 else rng.randrange(-4, 0x900)
    if rng.random() < 0.7:
        length = LENGTHS.get(arbitration_id, 8)
    else:
        length = rng.randrange(0, 9) if rng.random() < 0.9 else rng.randrange(9, 16)
    data = rng.randbytes(length)
    if length >= 2 and rng.random() < 0.5:
        data = protect(arbitration_id & 0x7FF, data)  # get past the CRC to the values
    return Frame(arbitration_id, data)


def test_can_decoder_raises_only_protocol_errors_on_100k_random_frames() -> None:
    rng = random.Random(20240611)
    decoded = 0
    torque = torque_checker()
    checkers: list[E2EChecker[Torque] | E2EChecker[Encoder]] = [
        torque,
        encoder_checker(1),
        encoder_checker(2),
    ]
    for _ in range(CASES):
        frame = _random_frame(rng)
        try:
            message = decode(frame)
        except ProtocolError:
            pass
        else:
            decoded += 1
            if isinstance(message, ParamRequest) and not math.isfinite(message.value):
                # a driver answers it (OUT_OF_RANGE, INVALID_REQUEST); a host never sends one
                with pytest.raises(RangeError):
                    message.encode()
            else:
                assert decode(message.encode()) == message
        for checker in checkers:
            with contextlib.suppress(ProtocolError):
                checker.accept(frame)
    assert 1000 < decoded < CASES - 1000  # both paths were exercised
    assert torque.counts.accepted + torque.counts.rejected == CASES


def test_serial_decoder_raises_nothing_on_100k_random_byte_streams() -> None:
    rng = random.Random(7)
    decoder = SerialDecoder()
    good = encode_serial(Frame(0x041, bytes(range(8))))
    fed = 0
    frames = 0
    for _ in range(CASES):
        chunk = rng.randbytes(rng.randrange(0, 24))
        if rng.random() < 0.3:
            chunk = chunk.replace(b"\x00", b"\x01") + b"\x00" + good
        fed += len(chunk)
        frames += len(decoder.feed(chunk))
    counts = decoder.counts
    assert counts.frames == frames > 0
    assert counts.dropped_bytes <= fed


def test_single_packet_decoder_raises_only_framing_errors_on_100k_random_packets() -> None:
    rng = random.Random(11)
    for _ in range(CASES):
        packet = rng.randbytes(rng.randrange(0, 20)).replace(b"\x00", b"")
        with contextlib.suppress(ProtocolError):
            decode_serial(packet)

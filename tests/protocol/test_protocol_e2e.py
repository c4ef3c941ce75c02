"""E2E Profile 2: the CRC agrees with cantools, and the receiver check rejects and counts."""

from __future__ import annotations

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given
from hypothesis import strategies as st

from firmware_protocol import (
    CounterError,
    CrcError,
    E2ECounts,
    Encoder,
    Frame,
    LengthError,
    Torque,
    UnknownIdError,
    encoder_checker,
    torque_checker,
)
from firmware_protocol.e2e import (
    byte_table,
    crc8,
    data_id,
    data_id_list,
    data_id_table,
    pair_table,
    profile2_crc,
    protect,
)


def test_crc8_has_the_crc8_autosar_check_value() -> None:
    assert crc8(b"123456789") == 0xDF


@given(st.integers(0, 0x7FF), st.binary(min_size=2, max_size=8))
def test_profile2_crc_agrees_with_cantools(arbitration_id: int, data: bytes) -> None:
    expected = compute_profile2_crc(data, data_id(arbitration_id, data[1] & 0x0F))
    assert profile2_crc(arbitration_id, data) == expected


@given(st.integers(0, 0x7FF), st.binary(min_size=2, max_size=8))
def test_a_protected_frame_carries_the_crc_cantools_computes(
    arbitration_id: int, data: bytes
) -> None:
    protected = protect(arbitration_id, data)
    assert protected[1:] == data[1:]
    assert protected[0] == compute_profile2_crc(protected, data_id(arbitration_id, data[1] & 0x0F))


IDS = data_id_table(8)
BYTES = [byte_table(8, position) for position in range(7)]
PAIRS = {position: pair_table(8, position) for position in (1, 3, 5)}


@given(st.binary(min_size=7, max_size=7), st.integers(0, 255))
def test_the_per_byte_tables_add_up_to_the_crc(tail: bytes, ident: int) -> None:
    crc = IDS[ident]
    for position, byte in enumerate(tail):
        crc ^= BYTES[position][byte]
    assert crc == crc8(tail + bytes((ident,)))
    pairs = IDS[ident] ^ BYTES[0][tail[0]]
    for position, table in PAIRS.items():
        pairs ^= table[tail[position] | tail[position + 1] << 8]
    assert pairs == crc


def test_every_protected_message_has_its_own_data_id_at_each_counter() -> None:
    lists = [data_id_list(0x002)] + [data_id_list(0x040 + node) for node in range(1, 32)]
    for ids in lists:
        assert len(ids) == 16 and len(set(ids)) == 16
    for counter in range(16):
        assert len({ids[counter] for ids in lists}) == len(lists)


def _torque(counter: int) -> Frame:
    return Torque(counter, 0.5, -0.5).encode()


def test_checker_accepts_a_stream_whose_counter_advances() -> None:
    checker = torque_checker()
    for cycle in range(40):
        assert checker.accept(_torque(cycle % 16)).counter == cycle % 16
    assert checker.counts == E2ECounts(accepted=40)


def test_checker_rejects_a_bad_crc_and_counts_it() -> None:
    checker = torque_checker()
    frame = _torque(1)
    corrupted = Frame(frame.arbitration_id, bytes([frame.data[0] ^ 0xFF]) + frame.data[1:])
    with pytest.raises(CrcError):
        checker.accept(corrupted)
    assert checker.counts.crc == 1
    assert checker.counts.rejected == 1
    assert checker.last_counter is None
    checker.accept(frame)
    assert checker.counts.accepted == 1


def test_checker_rejects_a_repeated_counter_and_counts_it() -> None:
    checker = torque_checker()
    checker.accept(_torque(5))
    with pytest.raises(CounterError) as raised:
        checker.accept(_torque(5))
    assert raised.value.kind == "repeated"
    assert checker.counts.repeated == 1
    checker.accept(_torque(6))
    assert checker.counts.accepted == 2


def test_checker_rejects_a_counter_that_goes_back_and_resynchronises() -> None:
    checker = torque_checker(max_delta=3)
    checker.accept(_torque(5))
    with pytest.raises(CounterError) as raised:
        checker.accept(_torque(4))
    assert raised.value.kind == "out_of_sequence"
    checker.accept(_torque(5))
    assert checker.counts == E2ECounts(accepted=2, out_of_sequence=1)


def test_checker_accepts_lost_frames_up_to_max_delta_and_counts_them() -> None:
    checker = torque_checker(max_delta=3)
    checker.accept(_torque(14))
    checker.accept(_torque(1))  # 15 and 0 lost
    with pytest.raises(CounterError):
        checker.accept(_torque(5))  # 2, 3, 4 lost: too many
    assert checker.counts == E2ECounts(accepted=2, lost=2, out_of_sequence=1)


def test_checker_rejects_a_counter_other_than_the_cycle_expects() -> None:
    checker = torque_checker()
    checker.accept(_torque(2), expected_counter=0x12)
    with pytest.raises(CounterError) as raised:
        checker.accept(_torque(2), expected_counter=0x13)
    assert raised.value.kind == "unexpected"
    checker.accept(_torque(12), expected_counter=0x1C)  # matches the cycle: a gap is fine
    assert checker.counts == E2ECounts(accepted=2, lost=9, unexpected=1)


def test_checker_rejects_other_identifiers_and_lengths_and_counts_them() -> None:
    checker = encoder_checker(2)
    with pytest.raises(UnknownIdError):
        checker.accept(Encoder(1, 0, 0, 0.0).encode())
    frame = Encoder(2, 0, 0, 0.0).encode()
    with pytest.raises(LengthError):
        checker.accept(Frame(frame.arbitration_id, frame.data[:7]))
    assert checker.counts == E2ECounts(wrong_id=1, length=1)
    assert checker.accept(frame).node_id == 2


def test_checker_reset_forgets_the_last_counter_but_keeps_counts() -> None:
    checker = torque_checker()
    checker.accept(_torque(3))
    checker.reset()
    checker.accept(_torque(3))
    assert checker.counts == E2ECounts(accepted=2)


def test_checker_refuses_a_max_delta_that_cannot_detect_going_back() -> None:
    with pytest.raises(ValueError, match="max_delta"):
        torque_checker(max_delta=8)

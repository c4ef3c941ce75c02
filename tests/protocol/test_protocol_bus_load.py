"""Bus load with worst-case bit stuffing stays within the budget at 1 kHz on 1 Mbit/s."""

from __future__ import annotations

import pytest

from firmware_protocol import bus_load, cycle_bits, frame_bits
from firmware_protocol.bus_load import LOAD_LIMIT, load_table
from firmware_protocol.files import SPEC_PATH


@pytest.mark.parametrize(("length", "bits"), [(0, 55), (1, 65), (2, 75), (6, 115), (8, 135)])
def test_frame_bits_are_those_of_worst_case_stuffing(length: int, bits: int) -> None:
    assert frame_bits(length) == bits


def test_a_cycle_is_sync_two_encoders_and_torque() -> None:
    assert cycle_bits() == frame_bits(1) + 2 * frame_bits(8) + frame_bits(6) == 450


def test_bus_load_at_1_khz_on_1_mbit_s_is_at_most_half() -> None:
    load = bus_load(1000.0, 1_000_000.0)
    assert load.load <= LOAD_LIMIT == 0.5
    assert load.background_bit_s == (2 * 10 + 200) * 135


def test_true_pose_is_sent_at_most_once_per_cycle() -> None:
    assert bus_load(100.0, 1e6).background_bit_s == (2 * 10 + 100) * 135


def test_frame_bits_refuses_a_frame_longer_than_8_bytes() -> None:
    with pytest.raises(ValueError, match="outside"):
        frame_bits(9)


def test_protocol_md_holds_the_table_the_function_computes() -> None:
    spec = SPEC_PATH.read_text(encoding="utf-8")
    assert load_table() in spec

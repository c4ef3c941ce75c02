"""PROTOCOL.md describes what the code does: every message, value, parameter and example."""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import Any

import pytest

from firmware_protocol import (
    PROTOCOL_VERSION,
    CommandCode,
    DriverState,
    Encoder,
    EncoderStatus,
    FaultCode,
    ParamOperation,
    ParamStatus,
    Sync,
    Torque,
    ValueType,
    encode_serial,
)
from firmware_protocol.bus_load import load_table
from firmware_protocol.files import SPEC_PATH
from firmware_protocol.ids import FIXED_IDS, NODE_BASES
from firmware_protocol.messages import MESSAGE_LENGTHS
from firmware_protocol.params import parameter_table

SPEC = SPEC_PATH.read_text(encoding="utf-8")


def _spaced(data: bytes) -> str:
    return " ".join(f"{byte:02x}" for byte in data)


def test_spec_states_the_protocol_version() -> None:
    assert SPEC.startswith(f"# AFSMC motor-driver protocol, version {PROTOCOL_VERSION}\n")


@pytest.mark.parametrize("name", sorted(MESSAGE_LENGTHS))
def test_spec_has_a_layout_section_for_every_message(name: str) -> None:
    if name in FIXED_IDS:
        identifier = f"0x{FIXED_IDS[name]:03X}"
    else:
        identifier = f"0x{NODE_BASES[name]:03X} + n"
    assert f"### {name} ({identifier}, {MESSAGE_LENGTHS[name]} byte" in SPEC
    assert f"| {identifier} | {name} | {MESSAGE_LENGTHS[name]} |" in SPEC


@pytest.mark.parametrize(
    "enum_type", [DriverState, FaultCode, CommandCode, ParamStatus, ParamOperation, ValueType]
)
def test_spec_lists_every_value_of_every_value_table(enum_type: type[enum.IntEnum]) -> None:
    for member in enum_type:
        name, value = member.name, int(member)
        forms = (
            f"| {name} | {value} |",
            f"| {value} | {name} |",
            f"{name} ({value})",
            f"{name} {value}",
        )
        assert any(form in SPEC for form in forms), member


def test_spec_holds_the_parameter_table_the_code_uses() -> None:
    assert parameter_table() in SPEC


def test_spec_holds_the_bus_load_table_the_code_computes() -> None:
    assert load_table() in SPEC


def test_spec_examples_are_what_the_codec_produces() -> None:
    assert _spaced(Torque(3, 1.234, -0.5).encode().data) in SPEC
    status = EncoderStatus.ENABLED | EncoderStatus.TORQUE_LIMITED
    assert _spaced(Encoder(1, 5, -123456, -12.345, status).encode().data) in SPEC
    assert _spaced(encode_serial(Sync(7).encode())) in SPEC


def test_spec_marks_true_pose_as_not_part_of_real_firmware() -> None:
    assert "**Not part of real motor-driver firmware.**" in SPEC


def test_spec_true_pose_table_has_the_dbc_layout(dbc_message: Callable[[str], Any]) -> None:
    for signal in dbc_message("TRUE_POSE").signals:
        kind = ("int" if signal.is_signed else "uint") + str(signal.length)
        assert f"| {signal.start}, {signal.length} | `{signal.name}` | {kind} |" in SPEC


def test_spec_tells_a_true_pose_receiver_to_unwrap_from_the_initial_pose() -> None:
    text = " ".join(SPEC.split())  # the phrases, wherever the lines break
    assert "The receiver unwraps by continuity, starting from the configured initial pose" in text
    assert "`unwrap_true_position(previous_m, wrapped_m)`" in text
    assert "masks `sync_counter` to its low 4 bits" in text


def test_spec_gives_the_serial_line_settings_the_hosts_use_by_default() -> None:
    from afsmc_hil.config.daemon import BusConfig
    from tools.bringup.host import DEFAULT_BAUD

    text = " ".join(SPEC.split())
    assert BusConfig().serial_baud == DEFAULT_BAUD
    assert f"Line settings: {DEFAULT_BAUD} baud unless both ends are set otherwise" in text
    assert "8 data bits, no parity, 1 stop bit, no flow control" in text

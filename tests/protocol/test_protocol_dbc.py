"""The DBC is consistent with itself and with the codec: ids, lengths, value tables, limits."""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import Any

import pytest

from firmware_protocol import (
    PROTOCOL_VERSION,
    SPEED_MAX_RAD_S,
    SPEED_MIN_RAD_S,
    TORQUE_MAX_NM,
    TORQUE_MIN_NM,
    CommandCode,
    DriverState,
    FaultCode,
    ParamId,
    ParamOperation,
    ParamStatus,
    ValueType,
    WheelSide,
)
from firmware_protocol.ids import FIXED_IDS, NODE_BASES
from firmware_protocol.messages import (
    HEADING_SCALE_RAD,
    MESSAGE_LENGTHS,
    POSE_MAX_M,
    POSE_MIN_M,
    POSE_SCALE_M,
    POSE_SPAN_M,
)


def _layout(message: Any) -> list[tuple[object, ...]]:
    return [
        (
            s.name,
            s.start,
            s.length,
            s.byte_order,
            s.is_signed,
            s.is_float,
            s.scale,
            s.offset,
            s.minimum,
            s.maximum,
            s.unit,
            s.is_multiplexer,
            s.multiplexer_ids,
            None if s.choices is None else {int(k): str(v) for k, v in s.choices.items()},
        )
        for s in message.signals
    ]


def test_dbc_holds_exactly_the_protocol_messages(dbc: Any) -> None:
    names = {message.name for message in dbc.messages}
    expected = set(FIXED_IDS) | {f"{name}_{node}" for name in NODE_BASES for node in (1, 2)}
    assert names == expected


@pytest.mark.parametrize("name", sorted(FIXED_IDS))
def test_fixed_messages_have_their_identifier(dbc: Any, name: str) -> None:
    assert dbc.get_message_by_name(name).frame_id == FIXED_IDS[name]
    assert not dbc.get_message_by_name(name).is_extended_frame


@pytest.mark.parametrize("name", sorted(NODE_BASES))
def test_per_driver_messages_are_base_plus_node_id_with_one_layout(dbc: Any, name: str) -> None:
    first, second = (dbc.get_message_by_name(f"{name}_{node}") for node in (1, 2))
    assert first.frame_id == NODE_BASES[name] + 1
    assert second.frame_id == NODE_BASES[name] + 2
    assert _layout(first) == _layout(second)
    assert first.length == second.length
    assert first.senders == ["DRIVER_1" if name != "PARAM_REQUEST" else "HOST"]


@pytest.mark.parametrize("name", sorted(MESSAGE_LENGTHS))
def test_every_message_has_the_codec_length_and_at_most_8_bytes(
    dbc_message: Callable[[str], Any], name: str
) -> None:
    assert dbc_message(name).length == MESSAGE_LENGTHS[name] <= 8


def test_signals_are_little_endian(dbc: Any) -> None:
    for message in dbc.messages:
        for signal in message.signals:
            assert signal.byte_order == "little_endian", f"{message.name}.{signal.name}"


VALUE_TABLES: list[tuple[str, str, type[enum.IntEnum]]] = [
    ("COMMAND", "command", CommandCode),
    ("HEARTBEAT", "state", DriverState),
    ("HEARTBEAT", "fault_code", FaultCode),
    ("HEARTBEAT", "wheel_side", WheelSide),
    ("FAULT", "fault_code", FaultCode),
    ("FAULT", "previous_state", DriverState),
    ("PARAM_REQUEST", "operation", ParamOperation),
    ("PARAM_REQUEST", "param_id", ParamId),
    ("PARAM_REQUEST", "value_type", ValueType),
    ("PARAM_RESPONSE", "status", ParamStatus),
    ("PARAM_RESPONSE", "param_id", ParamId),
    ("PARAM_RESPONSE", "value_type", ValueType),
]


@pytest.mark.parametrize(("message", "signal", "enum_type"), VALUE_TABLES)
def test_dbc_value_tables_are_the_python_enums(
    dbc_message: Callable[[str], Any], message: str, signal: str, enum_type: type[enum.IntEnum]
) -> None:
    choices = dbc_message(message).get_signal_by_name(signal).choices
    assert {int(k): str(v) for k, v in choices.items()} == {int(m): m.name for m in enum_type}


def test_dbc_states_the_protocol_version(dbc: Any) -> None:
    attributes = dbc.dbc.attributes
    assert attributes["ProtocolVersionMajor"].value == PROTOCOL_VERSION.major
    assert attributes["ProtocolVersionMinor"].value == PROTOCOL_VERSION.minor


def test_true_pose_is_marked_as_emulator_only(dbc_message: Callable[[str], Any]) -> None:
    comment = dbc_message("TRUE_POSE").comment
    assert "EMULATOR ONLY" in comment
    assert "NOT PART OF REAL MOTOR-DRIVER FIRMWARE" in comment
    assert dbc_message("TRUE_POSE").senders == ["EMULATOR"]


def test_true_pose_fills_its_8_bytes_with_a_4_bit_counter_and_10_um_positions(
    dbc_message: Callable[[str], Any],
) -> None:
    layout = [
        (s.name, s.start, s.length, s.is_signed, s.scale) for s in dbc_message("TRUE_POSE").signals
    ]
    assert layout == [
        ("sync_counter", 0, 4, False, 1),
        ("x_m", 4, 22, True, POSE_SCALE_M),
        ("y_m", 26, 22, True, POSE_SCALE_M),
        ("theta_rad", 48, 16, True, HEADING_SCALE_RAD),
    ]
    assert sum(length for _, _, length, _, _ in layout) == 64
    assert POSE_SCALE_M == 0.00001
    assert POSE_SPAN_M == 41.94304


def test_true_pose_comments_say_how_the_position_wraps_and_is_unwrapped(
    dbc_message: Callable[[str], Any],
) -> None:
    message = dbc_message("TRUE_POSE")
    assert "modulo 2^22 * 1e-5 m = 41.94304 m" in message.comment
    assert "unwraps them by continuity, starting from the configured initial pose" in (
        message.comment
    )
    for name in ("x_m", "y_m"):
        comment = message.get_signal_by_name(name).comment
        assert "modulo 41.94304 m" in comment
        assert "wraps from 20.97151 to -20.97152" in comment
    assert "Low 4 bits of the SYNC counter" in message.get_signal_by_name("sync_counter").comment


def test_cycle_times_are_those_of_the_default_cycle(dbc_message: Callable[[str], Any]) -> None:
    assert dbc_message("SYNC").cycle_time == 5
    assert dbc_message("TORQUE").cycle_time == 5
    assert dbc_message("ENCODER").cycle_time == 5
    assert dbc_message("HEARTBEAT").cycle_time == 100


@pytest.mark.parametrize(
    ("message", "signal", "minimum", "maximum"),
    [
        ("ENCODER", "speed_rad_s", SPEED_MIN_RAD_S, SPEED_MAX_RAD_S),
        ("TORQUE", "left_nm", TORQUE_MIN_NM, TORQUE_MAX_NM),
        ("TORQUE", "right_nm", TORQUE_MIN_NM, TORQUE_MAX_NM),
        ("TRUE_POSE", "x_m", POSE_MIN_M, POSE_MAX_M),
        ("TRUE_POSE", "y_m", POSE_MIN_M, POSE_MAX_M),
        ("ENCODER", "position_counts", -(2**31), 2**31 - 1),
    ],
)
def test_codec_limits_are_the_dbc_limits(
    dbc_message: Callable[[str], Any], message: str, signal: str, minimum: float, maximum: float
) -> None:
    dbc_signal = dbc_message(message).get_signal_by_name(signal)
    assert dbc_signal.minimum == pytest.approx(minimum, abs=1e-12)
    assert dbc_signal.maximum == pytest.approx(maximum, abs=1e-12)


def test_speed_and_torque_have_1_milli_resolution_over_32_units(
    dbc_message: Callable[[str], Any],
) -> None:
    speed = dbc_message("ENCODER").get_signal_by_name("speed_rad_s")
    torque = dbc_message("TORQUE").get_signal_by_name("left_nm")
    assert speed.scale == torque.scale == 0.001
    assert speed.maximum >= 30.0 and torque.maximum >= 30.0

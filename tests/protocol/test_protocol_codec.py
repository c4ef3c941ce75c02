"""The Python codec round-trips every message over its whole range and agrees with cantools."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc as _cantools_crc
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from firmware_protocol import (
    Command,
    CommandCode,
    CrcError,
    DriverState,
    Encoder,
    EncoderStatus,
    Fault,
    FaultCode,
    Frame,
    Heartbeat,
    LengthError,
    Message,
    ParamOperation,
    ParamRequest,
    ParamResponse,
    ParamStatus,
    RangeError,
    Sync,
    Torque,
    TruePose,
    UnknownIdError,
    ValueType,
    WheelSide,
    decode,
    message_name,
    position_delta_counts,
    unwrap_true_position,
    wrap_position_counts,
)
from firmware_protocol.e2e import data_id
from firmware_protocol.messages import (
    HEADING_SCALE_RAD,
    MESSAGE_LENGTHS,
    POSE_MAX_M,
    POSE_MIN_M,
    POSE_SCALE_M,
    POSE_SPAN_M,
)

# ------------------------------------------------------------------------------- strategies

nodes = st.integers(1, 31)
counters = st.integers(0, 15)
u8 = st.integers(0, 255)


def scaled(bits: int, scale: float) -> st.SearchStrategy[float]:
    """Every value of a signed ``bits``-wide signal, as a decoder computes it (raw * scale)."""
    return st.integers(-(2 ** (bits - 1)), 2 ** (bits - 1) - 1).map(lambda raw: raw * scale)


def typed_values() -> st.SearchStrategy[tuple[ValueType, int | float]]:
    return st.one_of(
        st.just((ValueType.NONE, 0)),
        st.tuples(st.just(ValueType.UINT32), st.integers(0, 2**32 - 1)),
        st.tuples(st.just(ValueType.INT32), st.integers(-(2**31), 2**31 - 1)),
        st.tuples(
            st.just(ValueType.FLOAT32),
            st.floats(width=32, allow_nan=False, allow_infinity=False),
        ),
    )


syncs = st.builds(Sync, u8)
commands = st.builds(Command, st.integers(0, 31), st.sampled_from(CommandCode))
torques = st.builds(Torque, counters, scaled(16, 0.001), scaled(16, 0.001))
encoders = st.builds(
    Encoder,
    nodes,
    counters,
    st.integers(-(2**31), 2**31 - 1),
    scaled(16, 0.001),
    st.integers(0, 15).map(EncoderStatus),
)
heartbeats = st.builds(
    Heartbeat,
    nodes,
    st.sampled_from(DriverState),
    st.sampled_from(FaultCode),
    u8,
    u8,
    st.booleans(),
    st.sampled_from(WheelSide),
    u8,
    st.integers(-128, 127),
    u8.map(lambda raw: raw * 0.25),
)
faults = st.builds(
    Fault,
    nodes,
    st.sampled_from(FaultCode),
    st.sampled_from(DriverState),
    st.integers(0, 2**16 - 1),
    st.integers(0, 2**32 - 1),
)
param_requests = st.builds(
    lambda node, operation, param_id, typed, tag: ParamRequest(
        node, operation, param_id, typed[0], typed[1], tag
    ),
    nodes,
    st.sampled_from(ParamOperation),
    u8,
    typed_values(),
    u8,
)
param_responses = st.builds(
    lambda node, status, param_id, typed, tag: ParamResponse(
        node, status, param_id, typed[0], typed[1], tag
    ),
    nodes,
    st.sampled_from(ParamStatus),
    u8,
    typed_values(),
    u8,
)
true_poses = st.builds(
    TruePose, counters, scaled(22, 0.00001), scaled(22, 0.00001), scaled(16, 0.0001)
)
"""TRUE_POSE as decoded (counter 0..15, x and y wrapped); see the TRUE_POSE tests for the wrap."""

MESSAGE_STRATEGIES: dict[str, st.SearchStrategy[Any]] = {
    "SYNC": syncs,
    "COMMAND": commands,
    "TORQUE": torques,
    "ENCODER": encoders,
    "HEARTBEAT": heartbeats,
    "FAULT": faults,
    "PARAM_REQUEST": param_requests,
    "PARAM_RESPONSE": param_responses,
    "TRUE_POSE": true_poses,
}
any_message: st.SearchStrategy[Message] = st.one_of(*MESSAGE_STRATEGIES.values())

E2E_MESSAGES = ("TORQUE", "ENCODER")
ENUM_SIGNALS = {
    "state",
    "fault_code",
    "previous_state",
    "command",
    "operation",
    "status",
    "value_type",
}


def compute_profile2_crc(data: bytes, ident: int) -> int:
    """cantools' AUTOSAR Profile 2 CRC of a frame of at least 2 bytes."""
    crc = _cantools_crc(data, ident)
    assert crc is not None
    return crc


def cantools_signals(message: Message, frame: Frame) -> dict[str, int | float]:
    """What cantools must decode from ``frame``: the message's signals plus its E2E CRC."""
    signals = message.signals()
    if message_name(message) in E2E_MESSAGES:
        signals = {"crc": frame.data[0], **signals}
    return signals


# ------------------------------------------------------------------------------- round trip


@pytest.mark.parametrize("name", sorted(MESSAGE_STRATEGIES))
def test_every_message_round_trips_over_its_whole_range(name: str) -> None:
    @given(MESSAGE_STRATEGIES[name])
    @settings(max_examples=150, deadline=None)
    def round_trip(message: Message) -> None:
        frame = message.encode()
        assert len(frame.data) == MESSAGE_LENGTHS[name]
        decoded = decode(frame)
        assert type(decoded) is type(message)
        assert decoded == message
        assert decoded.encode() == frame

    round_trip()


@given(any_message)
@settings(max_examples=300, deadline=None)
def test_type_specific_decode_agrees_with_dispatching_decode(message: Message) -> None:
    frame = message.encode()
    assert type(message).decode(frame) == decode(frame)


# ------------------------------------------------------------------------------- vs cantools


@given(message=any_message)
@settings(max_examples=400, deadline=None)
def test_cantools_decodes_every_encoded_frame_to_the_same_signals(
    message: Message, dbc_message: Callable[[str], Any]
) -> None:
    frame = message.encode()
    expected = cantools_signals(message, frame)
    decoded = dbc_message(message_name(message)).decode(frame.data, decode_choices=False)
    assert decoded == expected


def _raw_value(signal: Any) -> st.SearchStrategy[int | float]:
    if signal.is_float:
        return st.floats(width=32, allow_nan=False, allow_infinity=False)
    if signal.name in ENUM_SIGNALS:
        return st.sampled_from(sorted(int(value) for value in signal.choices))
    return st.integers(round(signal.minimum / signal.scale), round(signal.maximum / signal.scale))


@st.composite
def cantools_frames(draw: st.DrawFn, dbc: Any) -> tuple[Any, Frame]:
    """A frame cantools encodes from random raw signal values, with the E2E CRC applied."""
    message = draw(st.sampled_from([m for m in dbc.messages]))
    raw: dict[str, int | float] = {}
    multiplexer = next((s for s in message.signals if s.is_multiplexer), None)
    if multiplexer is not None:
        raw[multiplexer.name] = draw(_raw_value(multiplexer))
    for signal in message.signals:
        if signal.is_multiplexer:
            continue
        if signal.multiplexer_ids is not None and raw[multiplexer.name] not in (  # type: ignore[union-attr]
            signal.multiplexer_ids
        ):
            continue
        raw[signal.name] = draw(_raw_value(signal))
    data = bytearray(message.encode(raw, scaling=False, strict=True))
    if message.name.split("_")[0] in E2E_MESSAGES:
        data[0] = 0
        data[0] = compute_profile2_crc(bytes(data), data_id(message.frame_id, data[1] & 0x0F))
    return message, Frame(message.frame_id, bytes(data))


def test_codec_decodes_every_cantools_frame_to_the_same_signals(dbc: Any) -> None:
    @given(cantools_frames(dbc))
    @settings(max_examples=600, deadline=None)
    def agree(case: tuple[Any, Frame]) -> None:
        message, frame = case
        decoded = decode(frame)
        assert decoded.signals() == {
            name: value
            for name, value in message.decode(frame.data, decode_choices=False).items()
            if name != "crc"
        }
        assert decoded.encode() == frame

    agree()


finite = st.floats(allow_nan=False, allow_infinity=False)


@given(
    counter=counters,
    left_nm=st.floats(-32.768, 32.767),
    right_nm=st.floats(-32.768, 32.767),
)
@settings(max_examples=300, deadline=None)
def test_torque_encoding_rounds_like_cantools(
    counter: int, left_nm: float, right_nm: float, dbc_message: Callable[[str], Any]
) -> None:
    frame = Torque(counter, left_nm, right_nm).encode()
    data = bytearray(
        dbc_message("TORQUE").encode(
            {"crc": 0, "counter": counter, "left_nm": left_nm, "right_nm": right_nm}
        )
    )
    data[0] = compute_profile2_crc(bytes(data), data_id(0x002, counter))
    assert frame.data == bytes(data)


@given(node_id=nodes, position=st.integers(-(2**31), 2**31 - 1), speed=st.floats(-32.768, 32.767))
@settings(max_examples=300, deadline=None)
def test_encoder_encoding_rounds_like_cantools(
    node_id: int, position: int, speed: float, dbc_message: Callable[[str], Any]
) -> None:
    frame = Encoder(node_id, 9, position, speed, EncoderStatus.ENABLED).encode()
    signals = {
        "crc": 0,
        "counter": 9,
        "enabled": 1,
        "fault": 0,
        "torque_limited": 0,
        "torque_stale": 0,
        "position_counts": position,
        "speed_rad_s": speed,
    }
    data = bytearray(dbc_message("ENCODER").encode(signals))
    data[0] = compute_profile2_crc(bytes(data), data_id(0x040 + node_id, 9))
    assert frame.data == bytes(data)


@given(
    counter=counters,
    x_m=st.floats(POSE_MIN_M, POSE_MAX_M),
    y_m=st.floats(POSE_MIN_M, POSE_MAX_M),
    theta_rad=st.floats(-3.2768, 3.2767),
)
@settings(max_examples=200, deadline=None)
def test_true_pose_encoding_rounds_like_cantools(
    counter: int, x_m: float, y_m: float, theta_rad: float, dbc_message: Callable[[str], Any]
) -> None:
    frame = TruePose(counter, x_m, y_m, theta_rad).encode()
    signals = {"sync_counter": counter, "x_m": x_m, "y_m": y_m, "theta_rad": theta_rad}
    assert frame.data == dbc_message("TRUE_POSE").encode(signals)


# ------------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("message", "signal"),
    [
        (Sync(256), "counter"),
        (Sync(-1), "counter"),
        (Command(32, CommandCode.ENABLE), "node_id"),
        (Command(1, 9), "command"),  # type: ignore[arg-type]
        (Torque(16, 0.0, 0.0), "counter"),
        (Torque(0, 32.768, 0.0), "left_nm"),
        (Torque(0, 0.0, -32.769), "right_nm"),
        (Torque(0, math.nan, 0.0), "left_nm"),
        (Torque(0, 0.0, math.inf), "right_nm"),
        (Torque(0, 1e308, 0.0), "left_nm"),  # the quotient by the scale overflows a float
        (Torque(0, 0.0, -(10**400)), "right_nm"),  # an int beyond the float range
        (Encoder(0, 0, 0, 0.0), "node_id"),
        (Encoder(32, 0, 0, 0.0), "node_id"),
        (Encoder(1, -1, 0, 0.0), "counter"),
        (Encoder(1, 0, 2**31, 0.0), "position_counts"),
        (Encoder(1, 0, -(2**31) - 1, 0.0), "position_counts"),
        (Encoder(1, 0, 1.5, 0.0), "position_counts"),  # type: ignore[arg-type]
        (Encoder(1, 0, 0, 40.0), "speed_rad_s"),
        (Encoder(1, 0, 0, -1e308), "speed_rad_s"),
        (Encoder(1, 0, 0, 0.0, 16), "status"),  # type: ignore[arg-type]
        (Heartbeat(1, 4), "state"),  # type: ignore[arg-type]
        (Heartbeat(1, DriverState.IDLE, supply_voltage_v=64.0), "supply_voltage_v"),
        (Heartbeat(1, DriverState.IDLE, supply_voltage_v=10**400), "supply_voltage_v"),
        (Heartbeat(1, DriverState.IDLE, temperature_c=128), "temperature_c"),
        (Fault(1, 11, DriverState.IDLE), "fault_code"),  # type: ignore[arg-type]
        (Fault(1, FaultCode.ENCODER, DriverState.IDLE, uptime_ms=2**32), "uptime_ms"),
        (ParamRequest(1, ParamOperation.READ, 1, ValueType.NONE, 5), "value"),
        (ParamRequest(1, ParamOperation.WRITE, 1, ValueType.UINT32, -1), "value_uint32"),
        (ParamRequest(1, ParamOperation.WRITE, 1, ValueType.INT32, 2**31), "value_int32"),
        (ParamRequest(1, ParamOperation.WRITE, 6, ValueType.FLOAT32, 1e39), "value_float32"),
        (ParamRequest(1, ParamOperation.WRITE, 6, ValueType.FLOAT32, math.nan), "value_float32"),
        (ParamRequest(1, ParamOperation.WRITE, 6, ValueType.FLOAT32, 10**400), "value_float32"),
        (ParamResponse(1, ParamStatus.OK, 6, ValueType.FLOAT32, -(10**400)), "value_float32"),
        (ParamRequest(1, ParamOperation.WRITE, 256, ValueType.UINT32, 0), "param_id"),
        (ParamResponse(1, ParamStatus.OK, 1, ValueType.UINT32, 1, tag=256), "tag"),
        (TruePose(0, math.nan, 0.0, 0.0), "x_m"),
        (TruePose(0, 0.0, -math.inf, 0.0), "y_m"),
        (TruePose(0, "1", 0.0, 0.0), "x_m"),  # type: ignore[arg-type]
        (TruePose(0, 10**400, 0.0, 0.0), "x_m"),
        (TruePose(1.5, 0.0, 0.0, 0.0), "sync_counter"),  # type: ignore[arg-type]
        (TruePose(0, 0.0, 0.0, 3.5), "theta_rad"),
        (TruePose(0, 0.0, 0.0, math.nan), "theta_rad"),
        (TruePose(0, 0.0, 0.0, 1e308), "theta_rad"),
    ],
)
def test_encoding_an_out_of_range_value_raises_a_range_error_naming_it(
    message: Message, signal: str
) -> None:
    with pytest.raises(RangeError) as raised:
        message.encode()
    assert raised.value.signal == signal
    assert raised.value.message == message_name(message)
    assert f"{message_name(message)}.{signal}" in str(raised.value)


def test_range_error_message_names_message_signal_limits_and_value() -> None:
    with pytest.raises(
        RangeError, match=r"TORQUE\.left_nm: 40\.0 is outside \[-32\.768, 32\.767\] N\.m"
    ):
        Torque(0, 40.0, 0.0).encode()


@pytest.mark.parametrize("arbitration_id", [0x003, 0x020, 0x040, 0x7FF, 0x800, -1])
def test_decoding_an_unknown_identifier_raises_unknown_id_error(arbitration_id: int) -> None:
    with pytest.raises(UnknownIdError):
        decode(Frame(arbitration_id, bytes(8)))


@given(any_message, st.integers(0, 9))
def test_decoding_a_frame_of_the_wrong_length_raises_length_error(
    message: Message, length: int
) -> None:
    frame = message.encode()
    if length == len(frame.data):
        length = len(frame.data) + 1
    data = (frame.data + bytes(9))[:length]
    with pytest.raises(LengthError) as raised:
        decode(Frame(frame.arbitration_id, data))
    assert raised.value.expected == len(frame.data)
    assert raised.value.actual == length


@given(st.one_of(torques, encoders), st.data())
def test_any_single_bit_flip_of_a_protected_frame_raises_crc_error(
    message: Torque | Encoder, data: st.DataObject
) -> None:
    frame = message.encode()
    bit = data.draw(st.integers(0, 8 * len(frame.data) - 1))
    corrupted = bytearray(frame.data)
    corrupted[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(CrcError):
        decode(Frame(frame.arbitration_id, bytes(corrupted)))


def test_a_protected_frame_sent_under_another_node_id_fails_its_crc() -> None:
    frame = Encoder(1, 4, 1000, 1.0).encode()
    with pytest.raises(CrcError):
        decode(Frame(frame.arbitration_id + 1, frame.data))


def test_type_specific_decode_rejects_another_message() -> None:
    with pytest.raises(UnknownIdError, match="ENCODER"):
        Encoder.decode(Torque(0, 0.0, 0.0).encode())


# ------------------------------------------------------------------------------- byte-exact


@pytest.mark.parametrize(
    ("message", "arbitration_id", "data"),
    [
        (Sync(7), 0x001, "07"),
        (Command(0, CommandCode.EMERGENCY_STOP), 0x000, "0004"),
        (Torque(3, 1.234, -0.5), 0x002, "e003d2040cfe"),
        (
            Encoder(1, 5, -123456, -12.345, EncoderStatus.ENABLED | EncoderStatus.TORQUE_LIMITED),
            0x041,
            "f255c01dfeffc7cf",
        ),
        (Heartbeat(2, DriverState.ENABLED, supply_voltage_v=24.5), 0x0A2, "0200010000000062"),
        (
            ParamRequest(1, ParamOperation.WRITE, 6, ValueType.FLOAT32, 1.5, 9),
            0x061,
            "0206030900 00c03f",
        ),
        (TruePose(3, 0.00001, -0.00001, 0.0001), 0x7F0, "130000fc ffff0100"),
        (TruePose(255, 20.97152, -20.97153, 0.0), 0x7F0, "0f0000fe ff7f0000"),
    ],
)
def test_known_messages_encode_to_these_exact_bytes(
    message: Message, arbitration_id: int, data: str
) -> None:
    assert message.encode() == Frame(arbitration_id, bytes.fromhex(data.replace(" ", "")))


# ------------------------------------------------------------------------------- TRUE_POSE

pose_raws = st.integers(-(2**36), 2**36)
"""Positions in 10 um steps, to +-687 km: far beyond the int22 range."""
headings = st.integers(-(2**15), 2**15 - 1)


def wrapped22(raw: int) -> int:
    """The two's-complement int22 congruent to ``raw``: what the frame carries."""
    return (raw + 2**21) % 2**22 - 2**21


@given(counter=u8, x=pose_raws, y=pose_raws, theta=headings)
@settings(max_examples=300, deadline=None)
def test_true_pose_round_trips_over_the_whole_range_with_the_counter_and_position_wrapped(
    counter: int, x: int, y: int, theta: int
) -> None:
    pose = TruePose(counter, x * POSE_SCALE_M, y * POSE_SCALE_M, theta * HEADING_SCALE_RAD)
    decoded = decode(pose.encode())
    assert decoded == TruePose(
        counter & 0xF,
        wrapped22(x) * POSE_SCALE_M,
        wrapped22(y) * POSE_SCALE_M,
        theta * HEADING_SCALE_RAD,
    )
    assert decoded.encode() == pose.encode()


@given(
    counter=st.integers(-(2**40), 2**40),
    x_m=st.floats(-1e9, 1e9),
    y_m=st.floats(-1e9, 1e9),
    theta_rad=st.floats(-3.2768, 3.2767),
)
@settings(max_examples=300, deadline=None)
def test_true_pose_wraps_any_position_as_cantools_packs_the_congruent_raw_value(
    counter: int, x_m: float, y_m: float, theta_rad: float, dbc_message: Callable[[str], Any]
) -> None:
    raw = {
        "sync_counter": counter & 0xF,
        "x_m": wrapped22(round(x_m / POSE_SCALE_M)),
        "y_m": wrapped22(round(y_m / POSE_SCALE_M)),
        "theta_rad": round(theta_rad / HEADING_SCALE_RAD),
    }
    expected = dbc_message("TRUE_POSE").encode(raw, scaling=False, strict=True)
    assert TruePose(counter, x_m, y_m, theta_rad).encode().data == expected


@given(x_m=finite, y_m=finite)
def test_true_pose_encodes_every_finite_position_and_decodes_it_into_the_wrapped_range(
    x_m: float, y_m: float
) -> None:
    decoded = decode(TruePose(0, x_m, y_m, 0.0).encode())
    assert isinstance(decoded, TruePose)
    assert POSE_MIN_M <= decoded.x_m <= POSE_MAX_M
    assert POSE_MIN_M <= decoded.y_m <= POSE_MAX_M


@pytest.mark.parametrize("sync_counter", [0, 5, 15, 16, 37, 200, 255, 256, -1])
def test_true_pose_sends_the_low_4_bits_of_the_sync_counter(sync_counter: int) -> None:
    frame = TruePose(sync_counter, 1.0, -2.0, 0.5).encode()
    assert frame == TruePose(sync_counter & 0xF, 1.0, -2.0, 0.5).encode()
    assert TruePose.decode(frame).sync_counter == sync_counter & 0xF


def test_true_pose_position_wraps_from_the_top_of_the_range_to_the_bottom() -> None:
    assert TruePose.decode(TruePose(0, 20.97152, 0.0, 0.0).encode()).x_m == POSE_MIN_M
    assert TruePose.decode(TruePose(0, -20.97153, 0.0, 0.0).encode()).x_m == POSE_MAX_M
    assert TruePose(0, POSE_SPAN_M + 1.5, 0.0, 0.0).encode() == TruePose(0, 1.5, 0.0, 0.0).encode()


@given(x=st.integers(-(2**36), 2**36), offset_m=st.floats(-POSE_SPAN_M / 2, POSE_SPAN_M / 2))
@settings(max_examples=500, deadline=None)
def test_unwrapping_a_decoded_position_near_the_previous_one_gives_the_position_back(
    x: int, offset_m: float
) -> None:
    x_m = x * POSE_SCALE_M
    previous_m = x_m + offset_m
    # At exactly half a span two candidates one span apart can both be nearer than half a span
    # once rounded to floats (|x| ~ 1e4 m has a 2e-12 m ulp), so the tie is kept 1 nm clear.
    assume(abs(x_m - previous_m) < POSE_SPAN_M / 2 - 1e-9)
    wrapped = TruePose.decode(TruePose(0, x_m, 0.0, 0.0).encode()).x_m
    assert unwrap_true_position(previous_m, wrapped) == x_m


@given(previous_m=st.floats(-1e6, 1e6), wrapped=st.integers(-(2**21), 2**21 - 1))
def test_unwrapped_position_is_congruent_to_the_wrapped_one_and_within_half_a_span(
    previous_m: float, wrapped: int
) -> None:
    unwrapped_m = unwrap_true_position(previous_m, wrapped * POSE_SCALE_M)
    assert (round(unwrapped_m / POSE_SCALE_M) - wrapped) % 2**22 == 0
    assert abs(unwrapped_m - previous_m) <= POSE_SPAN_M / 2 + 1e-9


def test_a_receiver_unwraps_a_long_drive_by_continuity_from_the_initial_pose() -> None:
    initial_m = -3.25
    unwrapped_m = initial_m
    for cycle in range(0, 200_000, 7):  # 7 cm a frame, 2 km in all: 47 wraps
        x_m = initial_m + cycle * 0.01
        received = TruePose.decode(TruePose(cycle, x_m, -x_m, 0.0).encode())
        unwrapped_m = unwrap_true_position(unwrapped_m, received.x_m)
        assert unwrapped_m == pytest.approx(x_m, abs=POSE_SCALE_M)
    assert unwrapped_m > 47 * POSE_SPAN_M


# ------------------------------------------------------------------------------- helpers


@given(st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31) + 1, 2**31 - 1))
def test_position_delta_is_exact_across_the_int32_wrap(old: int, step: int) -> None:
    new = wrap_position_counts(old + step)
    assert position_delta_counts(new, old) == step


def test_torque_for_side_picks_the_wheel() -> None:
    torque = Torque(0, 1.0, -2.0)
    assert torque.for_side(WheelSide.LEFT) == 1.0
    assert torque.for_side(WheelSide.RIGHT) == -2.0


def test_torque_for_side_takes_the_wheel_side_parameter_as_read() -> None:
    # A READ of wheel_side answers a plain integer: 0 is the left wheel, not the right one.
    torque = Torque(0, 1.0, -2.0)
    assert torque.for_side(0) == 1.0
    assert torque.for_side(1) == -2.0
    with pytest.raises(RangeError, match="wheel_side"):
        torque.for_side(2)


def test_command_addresses_its_node_or_everyone() -> None:
    assert Command(0, CommandCode.ENABLE).addresses(7)
    assert Command(7, CommandCode.ENABLE).addresses(7)
    assert not Command(2, CommandCode.ENABLE).addresses(7)

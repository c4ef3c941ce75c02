"""The typed messages of the protocol and their encoding to and decoding from CAN frames.

Each message is an immutable NamedTuple whose fields are in physical units named with the unit
(``speed_rad_s``, ``left_nm``). ``message.encode()`` gives a Frame; ``Message.decode(frame)`` checks
that the frame is of that message, ``decode(frame)`` dispatches on the identifier. Layouts are
those of afsmc_drive.dbc.

Encoding a value outside its signal's range, or of the wrong type, raises RangeError; it never
clips, and wraps only the signals defined to wrap: TRUE_POSE's counter (masked to 4 bits) and
position (modulo ``POSE_SPAN_M``). Decoding checks the identifier (UnknownIdError), the data
length (LengthError), the E2E CRC of ENCODER and TORQUE (CrcError), enumeration values and
that a PARAM_RESPONSE's FLOAT32 value is finite (RangeError). A PARAM_REQUEST's FLOAT32 value is
decoded as sent, NaN and infinity included: the driver answers such a write OUT_OF_RANGE, which
it could not if the request did not decode (encoding still refuses to send one). Whether an E2E
counter is fresh is the receiver's business: see ``e2e_checker``.
Reserved bits are sent as zero and ignored on receipt (they are still covered by the CRC).

Scaled signals follow the DBC: raw = round(value / scale), value = raw * scale, as cantools
computes them, so both agree bit for bit. Pure computation, no I/O.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import NamedTuple, TypeAlias

from . import e2e
from .enums import (
    CommandCode,
    DriverState,
    EncoderStatus,
    FaultCode,
    ParamId,
    ParamOperation,
    ParamStatus,
    ValueType,
    WheelSide,
)
from .errors import CrcError, LengthError, RangeError, UnknownIdError
from .frame import Frame
from .ids import (
    COMMAND_ID,
    ENCODER_BASE,
    FAULT_BASE,
    HEARTBEAT_BASE,
    NODE_ID_MAX,
    NODE_ID_MIN,
    PARAM_REQUEST_BASE,
    PARAM_RESPONSE_BASE,
    SYNC_ID,
    TORQUE_ID,
    TRUE_POSE_ID,
    check_node_id,
)
from .signal_values import (
    bool_to_raw,
    enum_from_raw,
    enum_to_raw,
    int_to_raw,
    masked_int_to_raw,
    members,
    scaled_to_raw,
    wrapped_scaled_to_raw,
)
from .version import PROTOCOL_VERSION

# Signal scales and limits (raw limits are those of the signal's bit width).
SPEED_SCALE_RAD_S = 0.001
TORQUE_SCALE_NM = 0.001
SUPPLY_VOLTAGE_SCALE_V = 0.25
POSE_SCALE_M = 0.00001
HEADING_SCALE_RAD = 0.0001

SPEED_MIN_RAD_S = -32768 * SPEED_SCALE_RAD_S
SPEED_MAX_RAD_S = 32767 * SPEED_SCALE_RAD_S
TORQUE_MIN_NM = -32768 * TORQUE_SCALE_NM
TORQUE_MAX_NM = 32767 * TORQUE_SCALE_NM
POSITION_MIN_COUNTS = -(2**31)
POSITION_MAX_COUNTS = 2**31 - 1
POSE_MIN_M = -(2**21) * POSE_SCALE_M
POSE_MAX_M = (2**21 - 1) * POSE_SCALE_M
POSE_SPAN_M = 2**22 * POSE_SCALE_M
"""TRUE_POSE carries x and y modulo this span (41.94304 m), decoded to [POSE_MIN_M, POSE_MAX_M]."""

_INT16 = (-(2**15), 2**15 - 1)
_UINT32_MAX = 2**32 - 1

_new = tuple.__new__
_round = float.__round__
"""``round`` of a float without the builtin's dispatch (a quotient is always a float)."""
_BYTE = tuple(bytes((value,)) for value in range(256))

_STATES = members(DriverState)
_FAULT_CODES = members(FaultCode)
_COMMANDS = members(CommandCode)
_OPERATIONS = members(ParamOperation)
_PARAM_STATUSES = members(ParamStatus)
_VALUE_TYPES = members(ValueType)
_WHEEL_SIDES = members(WheelSide)
_PARAM_IDS = members(ParamId)


def wrap_position_counts(counts: int) -> int:
    """An unbounded count wrapped to int32 two's complement, as a driver sends it."""
    return ((counts + 2**31) & 0xFFFFFFFF) - 2**31


def position_delta_counts(new_counts: int, old_counts: int) -> int:
    """Signed count difference between two ENCODER positions across the int32 wrap-around.

    Correct while the wheel turns less than 2^31 counts between the two samples.
    """
    return wrap_position_counts(new_counts - old_counts)


def unwrap_true_position(previous_m: float, wrapped_m: float) -> float:
    """The position congruent to ``wrapped_m`` modulo ``POSE_SPAN_M`` nearest ``previous_m``.

    A TRUE_POSE receiver keeps the last unwrapped x (and y), starting from the configured initial
    pose, and passes each decoded ``x_m`` here with it. Correct while the robot moves less than
    half the span (20.97152 m) between two received frames. The result is on the 10 um grid, as
    ``x_m`` is, so a position round-trips exactly: ``unwrap(prev, decoded x) == x``. Both
    arguments must be finite (ValueError or OverflowError otherwise).
    """
    raw = round(wrapped_m / POSE_SCALE_M)
    turns = round((previous_m / POSE_SCALE_M - raw) / 2**22)
    return (raw + turns * 2**22) * POSE_SCALE_M


def _check_length(message: str, data: bytes, length: int) -> None:
    if len(data) != length:
        raise LengthError(message, length, len(data))


def _explain(message: str, check: Callable[[], object]) -> RangeError:
    """The RangeError the checked conversions raise (the slow path after a failed fast one)."""
    try:
        check()
    except RangeError as error:
        return error
    return RangeError(message, "*", None, reason="cannot be encoded")


def _signed16(raw: int) -> int:
    return (raw ^ 0x8000) - 0x8000


def _signed22(raw: int) -> int:
    return (raw ^ 0x200000) - 0x200000


# ---------------------------------------------------------------------------------------- SYNC


class Sync(NamedTuple):
    """Start of a control cycle, host -> every driver, at each control deadline."""

    counter: int
    """Cycle counter, +1 per cycle, wraps 255 -> 0; its low 4 bits are the cycle's E2E counter."""

    def encode(self) -> Frame:
        """The SYNC frame (1 byte)."""
        return _new(Frame, (SYNC_ID, _BYTE[int_to_raw("SYNC", "counter", self.counter, 0, 255)]))

    @classmethod
    def decode(cls, frame: Frame) -> Sync:
        """The SYNC in ``frame``."""
        if frame[0] != SYNC_ID:
            raise UnknownIdError(frame[0], "SYNC")
        return _decode_sync(frame[0], frame[1])

    def signals(self) -> dict[str, int | float]:
        """DBC signal name -> value."""
        return {"counter": self.counter}


def _decode_sync(arbitration_id: int, data: bytes) -> Sync:
    _check_length("SYNC", data, 1)
    return _new(Sync, (data[0],))


# ------------------------------------------------------------------------------------- COMMAND


class Command(NamedTuple):
    """A driver command, host -> one driver (``node_id``) or every driver (``node_id`` 0)."""

    node_id: int
    command: CommandCode

    def encode(self) -> Frame:
        """The COMMAND frame (2 bytes)."""
        node_id = int_to_raw("COMMAND", "node_id", self.node_id, 0, NODE_ID_MAX)
        command = enum_to_raw("COMMAND", "command", self.command, CommandCode)
        return _new(Frame, (COMMAND_ID, _BYTE[node_id] + _BYTE[command]))

    @classmethod
    def decode(cls, frame: Frame) -> Command:
        """The COMMAND in ``frame``."""
        if frame[0] != COMMAND_ID:
            raise UnknownIdError(frame[0], "COMMAND")
        return _decode_command(frame[0], frame[1])

    def addresses(self, node_id: int) -> bool:
        """Whether the driver with ``node_id`` must act on this command."""
        return self.node_id in (0, node_id)

    def signals(self) -> dict[str, int | float]:
        """DBC signal name -> value."""
        return {"node_id": self.node_id, "command": int(self.command)}


def _decode_command(arbitration_id: int, data: bytes) -> Command:
    _check_length("COMMAND", data, 2)
    node_id, command = data[0], data[1]
    if node_id > NODE_ID_MAX:
        raise RangeError("COMMAND", "node_id", node_id, 0, NODE_ID_MAX)
    return _new(Command, (node_id, enum_from_raw("COMMAND", "command", command, _COMMANDS)))


# -------------------------------------------------------------------------------------- TORQUE
# The fast paths below lean on two facts: struct.pack range-checks each field, and indexing a
# 65536-entry table with a negative int16 reads the entry of its two's-complement uint16.

# CRC input: counter (and reserved bits), left (2), right (2), data id.
_TORQUE = struct.Struct("<BBhh")
_pack_torque = _TORQUE.pack
_unpack_torque = _TORQUE.unpack
_TQ_L = e2e.pair_table(6, 1)
_TQ_R = e2e.pair_table(6, 3)
_TQ_K = e2e.head_table(TORQUE_ID, 6)


class Torque(NamedTuple):
    """Both wheel torques of one cycle, host -> drivers; E2E protected.

    A torque is positive when it drives the robot forward. Each driver applies the one of its
    ``WHEEL_SIDE`` parameter (``for_side``).
    """

    counter: int
    """E2E counter: the low 4 bits of the cycle's SYNC counter."""
    left_nm: float
    right_nm: float

    def encode(self) -> Frame:
        """The TORQUE frame (6 bytes) with its CRC."""
        counter, left_nm, right_nm = self
        try:
            left = _round(left_nm / 0.001)
            right = _round(right_nm / 0.001)
            if 0 <= counter <= 15:
                crc = _TQ_K[counter] ^ _TQ_L[left] ^ _TQ_R[right]
                return _new(Frame, (TORQUE_ID, _pack_torque(crc, counter, left, right)))
        except (TypeError, ValueError, OverflowError, IndexError, struct.error):
            pass
        raise _explain("TORQUE", self._check)

    def _check(self) -> None:
        int_to_raw("TORQUE", "counter", self.counter, 0, 15)
        scaled_to_raw("TORQUE", "left_nm", self.left_nm, TORQUE_SCALE_NM, *_INT16, "N.m")
        scaled_to_raw("TORQUE", "right_nm", self.right_nm, TORQUE_SCALE_NM, *_INT16, "N.m")

    @classmethod
    def decode(cls, frame: Frame) -> Torque:
        """The TORQUE in ``frame``, CRC checked."""
        if frame[0] != TORQUE_ID:
            raise UnknownIdError(frame[0], "TORQUE")
        return _decode_torque(frame[0], frame[1])

    def for_side(self, side: int) -> float:
        """The torque the driver of wheel ``side`` applies.

        ``side`` is a WheelSide or its number, as the ``wheel_side`` parameter reads (0 left,
        1 right); anything else raises RangeError.
        """
        if side == WheelSide.LEFT:
            return self.left_nm
        if side == WheelSide.RIGHT:
            return self.right_nm
        raise RangeError("TORQUE", "wheel_side", side, reason="is not a WheelSide (0 or 1)")

    def signals(self) -> dict[str, int | float]:
        """DBC signal name -> value (the CRC is computed by ``encode``)."""
        return {"counter": self.counter, "left_nm": self.left_nm, "right_nm": self.right_nm}


def _decode_torque(arbitration_id: int, data: bytes) -> Torque:
    try:
        crc, flags, left, right = _unpack_torque(data)
    except struct.error:
        raise LengthError("TORQUE", 6, len(data)) from None
    expected = _TQ_K[flags] ^ _TQ_L[left] ^ _TQ_R[right]
    if crc != expected:
        raise CrcError("TORQUE", expected, crc)
    return _new(Torque, (flags & 15, left * 0.001, right * 0.001))


# ------------------------------------------------------------------------------------- ENCODER

# CRC input: counter and status, position low half (2), high half (2), speed (2), data id.
_ENCODER = struct.Struct("<BBih")
_pack_encoder = _ENCODER.pack
_unpack_encoder = _ENCODER.unpack
_EN_B = e2e.pair_table(8, 1)
_EN_C = e2e.pair_table(8, 3)
_EN_D = e2e.pair_table(8, 5)
_EN_K: tuple[bytes, ...] = tuple(
    e2e.head_table(ENCODER_BASE + node_id, 8) if node_id else b"" for node_id in range(32)
)
"""Indexed by node id, then by byte 1 (counter and status)."""
_STATUS = tuple(EncoderStatus(bits) for bits in range(16))


class Encoder(NamedTuple):
    """A driver's encoder sample latched at SYNC, driver -> host; E2E protected.

    Position and speed are positive when the wheel drives the robot forward.
    """

    node_id: int
    counter: int
    """E2E counter: the low 4 bits of the SYNC counter this frame answers."""
    position_counts: int
    """int32 two's complement, wraps; see ``position_delta_counts``."""
    speed_rad_s: float
    status: EncoderStatus = EncoderStatus(0)

    def encode(self) -> Frame:
        """The ENCODER frame (8 bytes) with its CRC."""
        node_id, counter, position, speed_rad_s, status = self
        try:
            speed = _round(speed_rad_s / 0.001)
            if 0 <= counter <= 15 and 0 <= status <= 15 and 0 < node_id < 32:
                flags = counter | (status << 4)
                crc = (
                    _EN_K[node_id][flags]
                    ^ _EN_B[position & 0xFFFF]
                    ^ _EN_C[position >> 16]
                    ^ _EN_D[speed]
                )
                return _new(
                    Frame, (ENCODER_BASE + node_id, _pack_encoder(crc, flags, position, speed))
                )
        except (TypeError, ValueError, OverflowError, IndexError, struct.error):
            pass
        raise _explain("ENCODER", self._check)

    def _check(self) -> None:
        check_node_id(self.node_id, "ENCODER")
        int_to_raw("ENCODER", "counter", self.counter, 0, 15)
        int_to_raw(
            "ENCODER",
            "position_counts",
            self.position_counts,
            POSITION_MIN_COUNTS,
            POSITION_MAX_COUNTS,
        )
        scaled_to_raw(
            "ENCODER", "speed_rad_s", self.speed_rad_s, SPEED_SCALE_RAD_S, *_INT16, "rad/s"
        )
        int_to_raw("ENCODER", "status", self.status, 0, 15)

    @classmethod
    def decode(cls, frame: Frame) -> Encoder:
        """The ENCODER in ``frame``, CRC checked."""
        return _decode_encoder(_node_frame_id(frame, ENCODER_BASE, "ENCODER"), frame[1])

    @property
    def enabled(self) -> bool:
        """The driver is ENABLED."""
        return bool(self.status & EncoderStatus.ENABLED)

    @property
    def fault(self) -> bool:
        """The driver is in FAULT."""
        return bool(self.status & EncoderStatus.FAULT)

    def signals(self) -> dict[str, int | float]:
        """DBC signal name -> value (the CRC is computed by ``encode``)."""
        status = int(self.status)
        return {
            "counter": self.counter,
            "enabled": status & 1,
            "fault": (status >> 1) & 1,
            "torque_limited": (status >> 2) & 1,
            "torque_stale": (status >> 3) & 1,
            "position_counts": self.position_counts,
            "speed_rad_s": self.speed_rad_s,
        }


def _decode_encoder(arbitration_id: int, data: bytes) -> Encoder:
    try:
        crc, flags, position, speed = _unpack_encoder(data)
    except struct.error:
        raise LengthError("ENCODER", 8, len(data)) from None
    node_id = arbitration_id & 0x1F
    expected = (
        _EN_K[node_id][flags] ^ _EN_B[position & 0xFFFF] ^ _EN_C[position >> 16] ^ _EN_D[speed]
    )
    if crc != expected:
        raise CrcError("ENCODER", expected, crc)
    return _new(Encoder, (node_id, flags & 15, position, speed * 0.001, _STATUS[flags >> 4]))


# ----------------------------------------------------------------------------------- HEARTBEAT

_HEARTBEAT = struct.Struct("<BBBBBBbB")


class Heartbeat(NamedTuple):
    """A driver's periodic status, driver -> host, every heartbeat period and on state changes."""

    node_id: int
    state: DriverState
    fault_code: FaultCode = FaultCode.NONE
    protocol_major: int = PROTOCOL_VERSION.major
    protocol_minor: int = PROTOCOL_VERSION.minor
    params_unsaved: bool = False
    """Parameters differ from those in non-volatile memory (cleared by SAVE_PARAMETERS)."""
    wheel_side: WheelSide = WheelSide.LEFT
    torque_rejects: int = 0
    """TORQUE frames rejected by the E2E check since boot, modulo 256."""
    temperature_c: int = 0
    supply_voltage_v: float = 0.0

    def encode(self) -> Frame:
        """The HEARTBEAT frame (8 bytes)."""
        m = "HEARTBEAT"
        node_id = check_node_id(self.node_id, m)
        flags = bool_to_raw(m, "params_unsaved", self.params_unsaved) | (
            enum_to_raw(m, "wheel_side", self.wheel_side, WheelSide) << 1
        )
        data = _HEARTBEAT.pack(
            enum_to_raw(m, "state", self.state, DriverState),
            enum_to_raw(m, "fault_code", self.fault_code, FaultCode),
            int_to_raw(m, "protocol_major", self.protocol_major, 0, 255),
            int_to_raw(m, "protocol_minor", self.protocol_minor, 0, 255),
            flags,
            int_to_raw(m, "torque_rejects", self.torque_rejects, 0, 255),
            int_to_raw(m, "temperature_c", self.temperature_c, -128, 127),
            scaled_to_raw(m, "supply_voltage_v", self.supply_voltage_v, 0.25, 0, 255, "V"),
        )
        return _new(Frame, (HEARTBEAT_BASE + node_id, data))

    @classmethod
    def decode(cls, frame: Frame) -> Heartbeat:
        """The HEARTBEAT in ``frame``."""
        return _decode_heartbeat(_node_frame_id(frame, HEARTBEAT_BASE, "HEARTBEAT"), frame[1])

    def signals(self) -> dict[str, int | float]:
        """DBC signal name -> value."""
        return {
            "state": int(self.state),
            "fault_code": int(self.fault_code),
            "protocol_major": self.protocol_major,
            "protocol_minor": self.protocol_minor,
            "params_unsaved": int(self.params_unsaved),
            "wheel_side": int(self.wheel_side),
            "torque_rejects": self.torque_rejects,
            "temperature_c": self.temperature_c,
            "supply_voltage_v": self.supply_voltage_v,
        }


def _decode_heartbeat(arbitration_id: int, data: bytes) -> Heartbeat:
    m = "HEARTBEAT"
    _check_length(m, data, 8)
    state, fault, major, minor, flags, rejects, temperature, voltage = _HEARTBEAT.unpack(data)
    return _new(
        Heartbeat,
        (
            arbitration_id & 0x1F,
            enum_from_raw(m, "state", state, _STATES),
            enum_from_raw(m, "fault_code", fault, _FAULT_CODES),
            major,
            minor,
            bool(flags & 1),
            _WHEEL_SIDES[(flags >> 1) & 1],
            rejects,
            temperature,
            voltage * 0.25,
        ),
    )


# --------------------------------------------------------------------------------------- FAULT

_FAULT = struct.Struct("<BBHI")


class Fault(NamedTuple):
    """A fault report, driver -> host, on entering FAULT and on each further fault in FAULT."""

    node_id: int
    fault_code: FaultCode
    previous_state: DriverState
    """The state the driver was in when the fault occurred."""
    detail: int = 0
    """Fault-code specific (PROTOCOL.md, "Fault codes")."""
    uptime_ms: int = 0
    """Driver uptime at the fault, wraps after 2^32 ms."""

    def encode(self) -> Frame:
        """The FAULT frame (8 bytes)."""
        m = "FAULT"
        node_id = check_node_id(self.node_id, m)
        data = _FAULT.pack(
            enum_to_raw(m, "fault_code", self.fault_code, FaultCode),
            enum_to_raw(m, "previous_state", self.previous_state, DriverState),
            int_to_raw(m, "detail", self.detail, 0, 0xFFFF),
            int_to_raw(m, "uptime_ms", self.uptime_ms, 0, _UINT32_MAX),
        )
        return _new(Frame, (FAULT_BASE + node_id, data))

    @classmethod
    def decode(cls, frame: Frame) -> Fault:
        """The FAULT in ``frame``."""
        return _decode_fault(_node_frame_id(frame, FAULT_BASE, "FAULT"), frame[1])

    def signals(self) -> dict[str, int | float]:
        """DBC signal name -> value."""
        return {
            "fault_code": int(self.fault_code),
            "previous_state": int(self.previous_state),
            "detail": self.detail,
            "uptime_ms": self.uptime_ms,
        }


def _decode_fault(arbitration_id: int, data: bytes) -> Fault:
    _check_length("FAULT", data, 8)
    fault, state, detail, uptime = _FAULT.unpack(data)
    return _new(
        Fault,
        (
            arbitration_id & 0x1F,
            enum_from_raw("FAULT", "fault_code", fault, _FAULT_CODES),
            enum_from_raw("FAULT", "previous_state", state, _STATES),
            detail,
            uptime,
        ),
    )


# ------------------------------------------------------------------------- PARAM request/response

_PARAM_HEAD = struct.Struct("<BBBB")
_VALUE_STRUCTS = {
    ValueType.NONE: struct.Struct("<I"),
    ValueType.UINT32: struct.Struct("<I"),
    ValueType.INT32: struct.Struct("<i"),
    ValueType.FLOAT32: struct.Struct("<f"),
}
_VALUE_SIGNALS = {
    ValueType.UINT32: "value_uint32",
    ValueType.INT32: "value_int32",
    ValueType.FLOAT32: "value_float32",
}


def _value_bytes(message: str, value_type: ValueType, value: object) -> bytes:
    if value_type is ValueType.NONE:
        if value != 0:
            raise RangeError(message, "value", value, reason="must be 0 when value_type is NONE")
        return bytes(4)
    if value_type is ValueType.UINT32:
        raw: int | float = int_to_raw(message, "value_uint32", value, 0, _UINT32_MAX)
    elif value_type is ValueType.INT32:
        raw = int_to_raw(message, "value_int32", value, -(2**31), 2**31 - 1)
    else:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise RangeError(message, "value_float32", value, reason="is not a number")
        try:
            raw = float(value)
        except OverflowError:  # an int beyond the float range
            raise RangeError(
                message, "value_float32", value, reason="is outside the float32 range"
            ) from None
        if not math.isfinite(raw):
            raise RangeError(message, "value_float32", value, reason="is not finite")
    try:
        return _VALUE_STRUCTS[value_type].pack(raw)
    except OverflowError:
        raise RangeError(
            message, "value_float32", value, reason="is outside the float32 range"
        ) from None


def _value_from_bytes(
    message: str, value_type: ValueType, data: bytes, *, finite: bool
) -> int | float:
    """The value signal `value_type` selects; with `finite`, RangeError for a NaN or infinity."""
    if value_type is ValueType.NONE:
        return 0
    value: int | float = _VALUE_STRUCTS[value_type].unpack_from(data, 4)[0]
    if finite and value_type is ValueType.FLOAT32 and not math.isfinite(value):
        raise RangeError(message, "value_float32", value, reason="is not finite")
    return value


def _value_signals(value_type: ValueType, value: int | float) -> dict[str, int | float]:
    signal = _VALUE_SIGNALS.get(value_type)
    return {} if signal is None else {signal: value}


class ParamRequest(NamedTuple):
    """A parameter read or write, host -> one driver. See ``params`` for typed constructors.

    A FLOAT32 value is rounded to float32 on encoding, which refuses NaN and infinity; decoding
    keeps them, for the driver to refuse (PROTOCOL.md section 8).
    """

    node_id: int
    operation: ParamOperation
    param_id: int
    """A ``ParamId`` for the parameters defined here; any 0..255 can be sent."""
    value_type: ValueType = ValueType.NONE
    value: int | float = 0
    tag: int = 0
    """Chosen by the host, echoed by the response, to match the two."""

    def encode(self) -> Frame:
        """The PARAM_REQUEST frame (8 bytes)."""
        m = "PARAM_REQUEST"
        node_id = check_node_id(self.node_id, m)
        value_type = _VALUE_TYPES[enum_to_raw(m, "value_type", self.value_type, ValueType)]
        head = _PARAM_HEAD.pack(
            enum_to_raw(m, "operation", self.operation, ParamOperation),
            int_to_raw(m, "param_id", self.param_id, 0, 255),
            value_type,
            int_to_raw(m, "tag", self.tag, 0, 255),
        )
        return _new(
            Frame, (PARAM_REQUEST_BASE + node_id, head + _value_bytes(m, value_type, self.value))
        )

    @classmethod
    def decode(cls, frame: Frame) -> ParamRequest:
        """The PARAM_REQUEST in ``frame``."""
        arbitration_id = _node_frame_id(frame, PARAM_REQUEST_BASE, "PARAM_REQUEST")
        return _decode_param_request(arbitration_id, frame[1])

    def signals(self) -> dict[str, int | float]:
        """DBC signal name -> value (the value signal is the one ``value_type`` selects)."""
        return {
            "operation": int(self.operation),
            "param_id": int(self.param_id),
            "value_type": int(self.value_type),
            "tag": self.tag,
            **_value_signals(self.value_type, self.value),
        }


def _decode_param_request(arbitration_id: int, data: bytes) -> ParamRequest:
    m = "PARAM_REQUEST"
    _check_length(m, data, 8)
    operation, param_id, value_type, tag = _PARAM_HEAD.unpack_from(data)
    kind = enum_from_raw(m, "value_type", value_type, _VALUE_TYPES)
    return _new(
        ParamRequest,
        (
            arbitration_id & 0x1F,
            enum_from_raw(m, "operation", operation, _OPERATIONS),
            _PARAM_IDS.get(param_id, param_id),
            kind,
            _value_from_bytes(m, kind, data, finite=False),
            tag,
        ),
    )


class ParamResponse(NamedTuple):
    """The answer to a ParamRequest, driver -> host: status and the value after the request."""

    node_id: int
    status: ParamStatus
    param_id: int
    value_type: ValueType = ValueType.NONE
    value: int | float = 0
    tag: int = 0
    """The request's tag."""

    def encode(self) -> Frame:
        """The PARAM_RESPONSE frame (8 bytes)."""
        m = "PARAM_RESPONSE"
        node_id = check_node_id(self.node_id, m)
        value_type = _VALUE_TYPES[enum_to_raw(m, "value_type", self.value_type, ValueType)]
        head = _PARAM_HEAD.pack(
            enum_to_raw(m, "status", self.status, ParamStatus),
            int_to_raw(m, "param_id", self.param_id, 0, 255),
            value_type,
            int_to_raw(m, "tag", self.tag, 0, 255),
        )
        return _new(
            Frame, (PARAM_RESPONSE_BASE + node_id, head + _value_bytes(m, value_type, self.value))
        )

    @classmethod
    def decode(cls, frame: Frame) -> ParamResponse:
        """The PARAM_RESPONSE in ``frame``."""
        arbitration_id = _node_frame_id(frame, PARAM_RESPONSE_BASE, "PARAM_RESPONSE")
        return _decode_param_response(arbitration_id, frame[1])

    def signals(self) -> dict[str, int | float]:
        """DBC signal name -> value (the value signal is the one ``value_type`` selects)."""
        return {
            "status": int(self.status),
            "param_id": int(self.param_id),
            "value_type": int(self.value_type),
            "tag": self.tag,
            **_value_signals(self.value_type, self.value),
        }


def _decode_param_response(arbitration_id: int, data: bytes) -> ParamResponse:
    m = "PARAM_RESPONSE"
    _check_length(m, data, 8)
    status, param_id, value_type, tag = _PARAM_HEAD.unpack_from(data)
    kind = enum_from_raw(m, "value_type", value_type, _VALUE_TYPES)
    return _new(
        ParamResponse,
        (
            arbitration_id & 0x1F,
            enum_from_raw(m, "status", status, _PARAM_STATUSES),
            _PARAM_IDS.get(param_id, param_id),
            kind,
            _value_from_bytes(m, kind, data, finite=True),
            tag,
        ),
    )


# ----------------------------------------------------------------------------------- TRUE_POSE

_UINT64 = struct.Struct("<Q")
_pack_u64 = _UINT64.pack
_unpack_u64 = _UINT64.unpack


class TruePose(NamedTuple):
    """EMULATOR ONLY, not part of real driver firmware: the robot's true pose from the physics.

    Latched at the SYNC instant of its cycle, sent at most at 200 Hz. Two signals wrap by design,
    so ``encode`` never refuses them: the counter is masked to its 4 bits and x and y are sent
    modulo ``POSE_SPAN_M`` (41.94304 m). ``decode`` gives the counter in 0..15 and x and y in
    [-20.97152, 20.97151] m; a receiver unwraps them with ``unwrap_true_position``.
    """

    sync_counter: int
    """Low 4 bits of the SYNC counter of the cycle the pose was latched in. Encoding masks it
    (``sync_counter & 0xF``), so the full 8-bit SYNC counter may be given."""
    x_m: float
    """World-frame x; any finite value, sent modulo ``POSE_SPAN_M`` in 10 um steps."""
    y_m: float
    """World-frame y; any finite value, sent modulo ``POSE_SPAN_M`` in 10 um steps."""
    theta_rad: float
    """Heading, wrapped to [-pi, pi]."""

    def encode(self) -> Frame:
        """The TRUE_POSE frame (8 bytes): counter masked, x and y wrapped, theta range-checked."""
        counter, x_m, y_m, theta_rad = self
        try:
            theta = _round(theta_rad / 0.0001)
            if -32768 <= theta <= 32767:
                packed = (
                    (counter & 0xF)
                    | (_round(x_m / 0.00001) & 0x3FFFFF) << 4
                    | (_round(y_m / 0.00001) & 0x3FFFFF) << 26
                    | (theta & 0xFFFF) << 48
                )
                return _new(Frame, (TRUE_POSE_ID, _pack_u64(packed)))
        except (TypeError, ValueError, OverflowError):
            pass
        return self._encode_checked()

    def _encode_checked(self) -> Frame:
        """``encode`` with every conversion checked, for the values the fast path cannot take.

        Raises the RangeError that names the bad signal; wraps even a position too large to be
        divided by the scale in floating point (above about 1e303 m).
        """
        m = "TRUE_POSE"
        counter = masked_int_to_raw(m, "sync_counter", self.sync_counter, 4)
        x = wrapped_scaled_to_raw(m, "x_m", self.x_m, POSE_SCALE_M, 22)
        y = wrapped_scaled_to_raw(m, "y_m", self.y_m, POSE_SCALE_M, 22)
        theta = scaled_to_raw(m, "theta_rad", self.theta_rad, HEADING_SCALE_RAD, *_INT16, "rad")
        packed = counter | (x & 0x3FFFFF) << 4 | (y & 0x3FFFFF) << 26 | (theta & 0xFFFF) << 48
        return _new(Frame, (TRUE_POSE_ID, _pack_u64(packed)))

    @classmethod
    def decode(cls, frame: Frame) -> TruePose:
        """The TRUE_POSE in ``frame``: counter 0..15, x and y wrapped to [-20.97152, 20.97151] m."""
        if frame[0] != TRUE_POSE_ID:
            raise UnknownIdError(frame[0], "TRUE_POSE")
        return _decode_true_pose(frame[0], frame[1])

    def signals(self) -> dict[str, int | float]:
        """DBC signal name -> value: the fields as given (as the frame has them once decoded)."""
        return {
            "sync_counter": self.sync_counter,
            "x_m": self.x_m,
            "y_m": self.y_m,
            "theta_rad": self.theta_rad,
        }


def _decode_true_pose(arbitration_id: int, data: bytes) -> TruePose:
    try:
        (packed,) = _unpack_u64(data)
    except struct.error:
        raise LengthError("TRUE_POSE", 8, len(data)) from None
    return _new(
        TruePose,
        (
            packed & 0xF,
            _signed22(packed >> 4 & 0x3FFFFF) * 0.00001,
            _signed22(packed >> 26 & 0x3FFFFF) * 0.00001,
            _signed16(packed >> 48) * 0.0001,
        ),
    )


# ------------------------------------------------------------------------------------ dispatch

Message: TypeAlias = (
    Sync | Command | Torque | Encoder | Heartbeat | Fault | ParamRequest | ParamResponse | TruePose
)
"""Any decoded protocol message."""

MESSAGE_NAMES: dict[type[Message], str] = {
    Sync: "SYNC",
    Command: "COMMAND",
    Torque: "TORQUE",
    Encoder: "ENCODER",
    Heartbeat: "HEARTBEAT",
    Fault: "FAULT",
    ParamRequest: "PARAM_REQUEST",
    ParamResponse: "PARAM_RESPONSE",
    TruePose: "TRUE_POSE",
}
"""Message type -> protocol name (the DBC name, without the node suffix for per-driver ones)."""

MESSAGE_LENGTHS = {
    "SYNC": 1,
    "COMMAND": 2,
    "TORQUE": 6,
    "ENCODER": 8,
    "HEARTBEAT": 8,
    "FAULT": 8,
    "PARAM_REQUEST": 8,
    "PARAM_RESPONSE": 8,
    "TRUE_POSE": 8,
}
"""Protocol name -> data length in bytes; a frame of any other length is rejected."""

_Decoder: TypeAlias = Callable[[int, bytes], Message]

_DECODERS: dict[int, _Decoder] = {
    SYNC_ID: _decode_sync,
    COMMAND_ID: _decode_command,
    TORQUE_ID: _decode_torque,
    TRUE_POSE_ID: _decode_true_pose,
}
for _node in range(NODE_ID_MIN, NODE_ID_MAX + 1):
    _DECODERS[ENCODER_BASE + _node] = _decode_encoder
    _DECODERS[HEARTBEAT_BASE + _node] = _decode_heartbeat
    _DECODERS[FAULT_BASE + _node] = _decode_fault
    _DECODERS[PARAM_REQUEST_BASE + _node] = _decode_param_request
    _DECODERS[PARAM_RESPONSE_BASE + _node] = _decode_param_response
del _node


def _node_frame_id(frame: Frame, base: int, message: str) -> int:
    arbitration_id = frame[0]
    if not (
        isinstance(arbitration_id, int)
        and base + NODE_ID_MIN <= arbitration_id <= base + NODE_ID_MAX
    ):
        raise UnknownIdError(arbitration_id, message)
    return arbitration_id


def decode(frame: Frame) -> Message:
    """The message in ``frame``; raises a ProtocolError subclass, never anything else.

    UnknownIdError for an identifier outside the protocol, LengthError, CrcError, RangeError.
    """
    arbitration_id, data = frame
    try:
        decoder = _DECODERS[arbitration_id]
    except (KeyError, TypeError):
        raise UnknownIdError(arbitration_id) from None
    return decoder(arbitration_id, data)


def message_name(message: Message) -> str:
    """The protocol name of a message, e.g. ``"ENCODER"``."""
    return MESSAGE_NAMES[type(message)]


def is_protocol_id(arbitration_id: int) -> bool:
    """Whether ``arbitration_id`` belongs to a protocol message."""
    return arbitration_id in _DECODERS


__all__ = [
    "HEADING_SCALE_RAD",
    "MESSAGE_LENGTHS",
    "MESSAGE_NAMES",
    "POSE_MAX_M",
    "POSE_MIN_M",
    "POSE_SCALE_M",
    "POSE_SPAN_M",
    "POSITION_MAX_COUNTS",
    "POSITION_MIN_COUNTS",
    "SPEED_MAX_RAD_S",
    "SPEED_MIN_RAD_S",
    "SPEED_SCALE_RAD_S",
    "SUPPLY_VOLTAGE_SCALE_V",
    "TORQUE_MAX_NM",
    "TORQUE_MIN_NM",
    "TORQUE_SCALE_NM",
    "Command",
    "Encoder",
    "Fault",
    "Heartbeat",
    "Message",
    "ParamRequest",
    "ParamResponse",
    "Sync",
    "Torque",
    "TruePose",
    "decode",
    "is_protocol_id",
    "message_name",
    "position_delta_counts",
    "unwrap_true_position",
    "wrap_position_counts",
]

"""The driver parameters: one table of id, type, unit, range, default and access, and its rules.

The bring-up tool validates against this table before anything is sent, the emulator answers
requests with ``evaluate_request`` and PROTOCOL.md lists the same rows. Pure computation, no I/O.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from .enums import DriverState, ParamId, ParamOperation, ParamStatus, ValueType
from .errors import ParameterError, RangeError
from .messages import ParamRequest, ParamResponse

_UINT32_MAX = 2**32 - 1
_F32 = struct.Struct("<f")


def float32(value: float) -> float:
    """``value`` rounded to the nearest IEEE float32, as a FLOAT32 parameter carries it."""
    result: float = _F32.unpack(_F32.pack(value))[0]
    return result


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: how it is typed, bounded, defaulted and accessed."""

    param_id: ParamId
    name: str
    value_type: ValueType
    unit: str
    minimum: int | float
    maximum: int | float
    default: int | float | None
    """None for read-only parameters: the firmware reports them."""
    description: str
    read_only: bool = False
    reboot_required: bool = False
    """Takes effect after SAVE_PARAMETERS and REBOOT, not at once."""
    choices: tuple[int, ...] | None = None
    """The only allowed values, when the range alone does not say it."""

    def check(self, value: object) -> int | float:
        """``value`` as the driver will hold it, or RangeError naming the parameter and limits."""
        m, s = "PARAM", self.name
        if self.value_type is ValueType.FLOAT32:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise RangeError(m, s, value, reason="is not a number")
            try:
                number = float(value)  # an int too large for a float overflows here
            except OverflowError:
                raise RangeError(m, s, value, self.minimum, self.maximum, self.unit) from None
            if not math.isfinite(number):
                raise RangeError(m, s, value, reason="is not finite")
            try:
                held = float32(number)
            except OverflowError:
                raise RangeError(m, s, value, self.minimum, self.maximum, self.unit) from None
            if not float32(self.minimum) <= held <= float32(self.maximum):
                raise RangeError(m, s, value, self.minimum, self.maximum, self.unit)
            return held
        if isinstance(value, bool) or not isinstance(value, int):
            raise RangeError(m, s, value, reason="is not an integer")
        if self.choices is not None and value not in self.choices:
            raise RangeError(m, s, value, reason=f"is not one of {list(self.choices)}")
        if not self.minimum <= value <= self.maximum:
            raise RangeError(m, s, value, self.minimum, self.maximum, self.unit)
        return int(value)

    def accepts(self, value: object) -> bool:
        """Whether ``check(value)`` succeeds."""
        try:
            self.check(value)
        except RangeError:
            return False
        return True


def _rw(
    param_id: ParamId,
    value_type: ValueType,
    unit: str,
    minimum: float,
    maximum: float,
    default: float,
    description: str,
    *,
    reboot_required: bool = False,
    choices: tuple[int, ...] | None = None,
) -> ParamSpec:
    return ParamSpec(
        param_id,
        param_id.name.lower(),
        value_type,
        unit,
        minimum,
        maximum,
        default,
        description,
        reboot_required=reboot_required,
        choices=choices,
    )


def _ro(param_id: ParamId, unit: str, description: str) -> ParamSpec:
    return ParamSpec(
        param_id,
        param_id.name.lower(),
        ValueType.UINT32,
        unit,
        0,
        _UINT32_MAX,
        None,
        description,
        read_only=True,
    )


_U, _I, _F = ValueType.UINT32, ValueType.INT32, ValueType.FLOAT32
P = ParamId

PARAMETERS: dict[ParamId, ParamSpec] = {
    spec.param_id: spec
    for spec in (
        _rw(P.NODE_ID, _U, "", 1, 31, 1, "CAN node id", reboot_required=True),
        _rw(
            P.WHEEL_SIDE,
            _U,
            "",
            0,
            1,
            0,
            "wheel this driver moves: 0 left, 1 right; selects its TORQUE signal",
            choices=(0, 1),
        ),
        _rw(
            P.COUNTS_PER_REV,
            _U,
            "counts/rev",
            1,
            2**24,
            4096,
            "encoder counts per wheel revolution, after quadrature decoding",
        ),
        _rw(
            P.ENCODER_DIRECTION,
            _I,
            "",
            -1,
            1,
            1,
            "+1 or -1 so that position and speed are positive when the robot drives forward",
            choices=(-1, 1),
        ),
        _rw(
            P.MOTOR_DIRECTION,
            _I,
            "",
            -1,
            1,
            1,
            "+1 or -1 so that a positive torque drives the robot forward",
            choices=(-1, 1),
        ),
        _rw(
            P.TORQUE_LIMIT_NM,
            _F,
            "N.m",
            0.0,
            32.767,
            5.0,
            "commanded wheel torque is clipped to +-limit (ENCODER status TORQUE_LIMITED)",
        ),
        _rw(
            P.WATCHDOG_TIMEOUT_MS,
            _U,
            "ms",
            2,
            1000,
            25,
            "ENABLED without an accepted TORQUE frame for this long -> FAULT WATCHDOG",
        ),
        _rw(P.HEARTBEAT_PERIOD_MS, _U, "ms", 10, 1000, 100, "period of HEARTBEAT frames"),
        _rw(
            P.CURRENT_LOOP_TIME_CONSTANT_S,
            _F,
            "s",
            1e-5,
            0.1,
            0.001,
            "time constant of the torque (current) loop's first-order response",
        ),
        _rw(
            P.TORQUE_CONSTANT_NM_PER_A,
            _F,
            "N.m/A",
            0.001,
            100.0,
            0.5,
            "wheel torque per ampere of motor current, gearing included",
        ),
        _rw(
            P.CURRENT_LIMIT_A,
            _F,
            "A",
            0.1,
            200.0,
            10.0,
            "motor current above this trips FAULT OVERCURRENT",
        ),
        _rw(
            P.UNDERVOLTAGE_LIMIT_V,
            _F,
            "V",
            0.0,
            63.75,
            10.0,
            "supply voltage below this trips FAULT UNDERVOLTAGE",
        ),
        _rw(
            P.OVERVOLTAGE_LIMIT_V,
            _F,
            "V",
            0.0,
            63.75,
            60.0,
            "supply voltage above this trips FAULT OVERVOLTAGE",
        ),
        _rw(
            P.OVERTEMPERATURE_LIMIT_C,
            _F,
            "degC",
            0.0,
            150.0,
            85.0,
            "driver temperature above this trips FAULT OVERTEMPERATURE",
        ),
        _rw(
            P.CAN_BITRATE_KBIT_S,
            _U,
            "kbit/s",
            125,
            1000,
            1000,
            "CAN bit rate",
            reboot_required=True,
            choices=(125, 250, 500, 1000),
        ),
        _ro(P.FIRMWARE_VERSION, "", "firmware version, (major << 16) + (minor << 8) + patch"),
        _ro(P.PROTOCOL_VERSION, "", "protocol version, (major << 8) + minor, as in HEARTBEAT"),
        _ro(P.SERIAL_NUMBER, "", "serial number of the driver"),
        _ro(P.UPTIME_MS, "ms", "time since boot, wraps after 2^32 ms"),
    )
}
"""Every parameter, by id, in id order."""

del P

_BY_NAME = {spec.name: spec for spec in PARAMETERS.values()}
_BY_ID: dict[int, ParamSpec] = {int(spec.param_id): spec for spec in PARAMETERS.values()}


def parameter(key: int | str) -> ParamSpec:
    """The spec of a parameter by id (``ParamId`` or int) or by name (``"torque_limit_nm"``)."""
    spec = _BY_NAME.get(key.lower()) if isinstance(key, str) else _BY_ID.get(key)
    if spec is None:
        raise ParameterError(f"PARAM: {key!r} is not a parameter")
    return spec


def read_request(node_id: int, key: int | str, tag: int = 0) -> ParamRequest:
    """A PARAM_REQUEST reading a known parameter."""
    spec = parameter(key)
    return ParamRequest(node_id, ParamOperation.READ, spec.param_id, ValueType.NONE, 0, tag)


def write_request(node_id: int, key: int | str, value: object, tag: int = 0) -> ParamRequest:
    """A PARAM_REQUEST writing ``value``, checked against the table before anything is sent."""
    spec = parameter(key)
    if spec.read_only:
        raise ParameterError(f"PARAM.{spec.name}: read-only")
    held = spec.check(value)
    return ParamRequest(node_id, ParamOperation.WRITE, spec.param_id, spec.value_type, held, tag)


def evaluate_request(request: ParamRequest, state: DriverState) -> ParamStatus:
    """The status a driver answers ``request`` with, in state ``state`` (PROTOCOL.md rules).

    In order: unknown id; a READ carrying a value type is invalid; a WRITE of a read-only
    parameter; any WRITE while ENABLED; a value type other than the parameter's; a value out of
    range (a FLOAT32 NaN or infinity is out of every range). Reads are allowed in every state.
    """
    spec = _BY_ID.get(request.param_id)
    if spec is None:
        return ParamStatus.UNKNOWN_PARAMETER
    if request.operation is ParamOperation.READ:
        return (
            ParamStatus.OK if request.value_type is ValueType.NONE else ParamStatus.INVALID_REQUEST
        )
    if spec.read_only:
        return ParamStatus.READ_ONLY
    if state is DriverState.ENABLED:
        return ParamStatus.WRONG_STATE
    if request.value_type is not spec.value_type:
        return ParamStatus.TYPE_MISMATCH
    return ParamStatus.OK if spec.accepts(request.value) else ParamStatus.OUT_OF_RANGE


def response(request: ParamRequest, status: ParamStatus, value: int | float) -> ParamResponse:
    """The PARAM_RESPONSE to ``request``: ``value`` is the parameter's value after it.

    For an unknown parameter the response carries no value.
    """
    spec = _BY_ID.get(request.param_id)
    if spec is None:
        return ParamResponse(
            request.node_id, status, request.param_id, ValueType.NONE, 0, request.tag
        )
    return ParamResponse(
        request.node_id, status, request.param_id, spec.value_type, value, request.tag
    )


def defaults() -> dict[ParamId, int | float]:
    """The default value of every writable parameter."""
    return {spec.param_id: spec.default for spec in PARAMETERS.values() if spec.default is not None}


def pack_firmware_version(major: int, minor: int, patch: int) -> int:
    """The FIRMWARE_VERSION value of ``major.minor.patch`` (each 0..255)."""
    for name, part in (("major", major), ("minor", minor), ("patch", patch)):
        if not 0 <= part <= 255:
            raise RangeError("PARAM", f"firmware_version.{name}", part, 0, 255)
    return major << 16 | minor << 8 | patch


def unpack_firmware_version(value: int) -> tuple[int, int, int]:
    """``(major, minor, patch)`` of a FIRMWARE_VERSION value."""
    return (value >> 16) & 0xFF, (value >> 8) & 0xFF, value & 0xFF


def _number(value: int | float | None) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def parameter_table() -> str:
    """The parameter table of PROTOCOL.md (Markdown), one row per parameter."""
    lines = [
        "| id | name | type | unit | range | default | access | description |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for spec in PARAMETERS.values():
        if spec.choices is not None:
            allowed = ", ".join(str(choice) for choice in spec.choices)
        else:
            allowed = f"{_number(spec.minimum)} .. {_number(spec.maximum)}"
        access = "read-only" if spec.read_only else "read/write"
        if spec.reboot_required:
            access += ", after save + reboot"
        lines.append(
            f"| {int(spec.param_id)} | `{spec.name}` | {spec.value_type.name} | {spec.unit or '-'} "
            f"| {allowed} | {_number(spec.default)} | {access} | {spec.description} |"
        )
    return "\n".join(lines)

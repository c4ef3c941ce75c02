"""Value tables of the protocol: driver states, fault codes, commands, parameter service codes.

The numbers are those of the VAL_ tables in afsmc_drive.dbc. Pure computation, no I/O.
"""

from __future__ import annotations

import enum


class DriverState(enum.IntEnum):
    """The motor driver's state machine (PROTOCOL.md, "Driver state machine")."""

    BOOT = 0
    IDLE = 1
    ENABLED = 2
    FAULT = 3


class FaultCode(enum.IntEnum):
    """Why a driver is in FAULT; NONE when it is not."""

    NONE = 0
    WATCHDOG = 1
    OVERCURRENT = 2
    ENCODER = 3
    OVERTEMPERATURE = 4
    UNDERVOLTAGE = 5
    OVERVOLTAGE = 6
    EMERGENCY_STOP = 7
    PARAMETERS = 8
    BUS_OFF = 9
    INTERNAL = 10


class CommandCode(enum.IntEnum):
    """The command carried by a COMMAND frame."""

    ENABLE = 1
    DISABLE = 2
    CLEAR_FAULTS = 3
    EMERGENCY_STOP = 4
    REBOOT = 5
    SAVE_PARAMETERS = 6


class ParamOperation(enum.IntEnum):
    """What a PARAM_REQUEST asks for."""

    READ = 1
    WRITE = 2


class ParamStatus(enum.IntEnum):
    """The outcome of a parameter request, carried by PARAM_RESPONSE."""

    OK = 0
    UNKNOWN_PARAMETER = 1
    READ_ONLY = 2
    TYPE_MISMATCH = 3
    OUT_OF_RANGE = 4
    WRONG_STATE = 5
    INVALID_REQUEST = 6


class ValueType(enum.IntEnum):
    """How the 4 value bytes of a parameter frame are read: none, uint32, int32 or IEEE float32."""

    NONE = 0
    UINT32 = 1
    INT32 = 2
    FLOAT32 = 3


class WheelSide(enum.IntEnum):
    """Which wheel a driver moves, hence which TORQUE signal it applies."""

    LEFT = 0
    RIGHT = 1


class ParamId(enum.IntEnum):
    """Parameter identifiers; their type, unit, range and default are in ``params.PARAMETERS``."""

    NODE_ID = 1
    WHEEL_SIDE = 2
    COUNTS_PER_REV = 3
    ENCODER_DIRECTION = 4
    MOTOR_DIRECTION = 5
    TORQUE_LIMIT_NM = 6
    WATCHDOG_TIMEOUT_MS = 7
    HEARTBEAT_PERIOD_MS = 8
    CURRENT_LOOP_TIME_CONSTANT_S = 9
    TORQUE_CONSTANT_NM_PER_A = 10
    CURRENT_LIMIT_A = 11
    UNDERVOLTAGE_LIMIT_V = 12
    OVERVOLTAGE_LIMIT_V = 13
    OVERTEMPERATURE_LIMIT_C = 14
    CAN_BITRATE_KBIT_S = 15
    FIRMWARE_VERSION = 128
    PROTOCOL_VERSION = 129
    SERIAL_NUMBER = 130
    UPTIME_MS = 131


class EncoderStatus(enum.IntFlag):
    """Status bits of an ENCODER frame (bits 12..15 of the frame, in this order)."""

    ENABLED = 1
    """The driver is ENABLED."""
    FAULT = 2
    """The driver is in FAULT."""
    TORQUE_LIMITED = 4
    """The applied torque is clipped to the torque limit."""
    TORQUE_STALE = 8
    """ENABLED and no TORQUE frame was accepted since the previous SYNC."""

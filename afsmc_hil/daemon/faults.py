"""Why a run ends in FAULT: the causes, and the exception that carries one.

Raised by the drives (a driver that does not answer, a bus that fails) and by the loop (a torque
not finite, a runaway): the daemon catches it, stops the drives and ends the run in FAULT.
"""

from __future__ import annotations

import enum

from afsmc_hil.errors import AfsmcHilError


class FaultCause(enum.Enum):
    """Why a run ended in FAULT; the value is what the log and the exit message say."""

    CONNECT_TIMEOUT = "driver not found"
    PROTOCOL_VERSION = "incompatible protocol version"
    WHEEL_SIDE = "driver wheel side does not match its node id"
    PARAMETER = "parameter not accepted"
    ARM_TIMEOUT = "driver not enabled"
    ENCODER_MISSES = "encoder frames missed"
    HEARTBEAT_STALE = "heartbeat stale"
    DRIVER_FAULT = "driver fault"
    TORQUE_INVALID = "computed torque not finite or out of range"
    RUNAWAY = "tracking error beyond the safety limit"
    TRANSPORT = "bus failure"
    STOP_TIMEOUT = "driver not disabled"
    ANOTHER_CONTROLLER = "another controller on the bus"
    INTERNAL = "internal error"


class DaemonFault(AfsmcHilError):
    """Raised to enter FAULT; carries the cause and a message naming things."""

    def __init__(self, cause: FaultCause, message: str) -> None:
        super().__init__(f"{cause.value}: {message}")
        self.cause = cause
        self.message = message


class StopRequested(AfsmcHilError):
    """A stop (SIGTERM, SIGINT, SIGHUP) was requested before the cycles began."""

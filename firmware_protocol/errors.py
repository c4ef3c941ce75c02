"""Protocol errors: one small hierarchy, each message naming the message, signal, limit and value.

Pure computation, no I/O.
"""

from __future__ import annotations


class ProtocolError(Exception):
    """Base of every error raised by the wire-protocol codec, E2E check and serial framing."""


class UnknownIdError(ProtocolError):
    """An arbitration identifier outside the protocol, or not of the expected message."""

    def __init__(self, arbitration_id: int, expected: str = "") -> None:
        self.arbitration_id = arbitration_id
        self.expected = expected
        what = f"a {expected} identifier" if expected else "a protocol identifier"
        super().__init__(f"arbitration id {_hex_id(arbitration_id)} is not {what}")


class LengthError(ProtocolError):
    """A frame whose data length is not the message's defined length."""

    def __init__(self, message: str, expected: int, actual: int) -> None:
        self.message = message
        self.expected = expected
        self.actual = actual
        super().__init__(f"{message}: data length {actual} bytes, expected {expected}")


class CrcError(ProtocolError):
    """A frame whose checksum (E2E CRC-8 on CAN, CRC-16 on the serial link) does not match."""

    def __init__(self, message: str, expected: int, actual: int) -> None:
        self.message = message
        self.expected = expected
        self.actual = actual
        width = 4 if expected > 0xFF or actual > 0xFF else 2
        super().__init__(
            f"{message}: CRC 0x{actual:0{width}X} received, 0x{expected:0{width}X} computed"
        )


class CounterError(ProtocolError):
    """An E2E counter that does not advance as the receiver requires.

    ``kind`` is ``"repeated"`` (same counter as the last accepted frame), ``"out_of_sequence"``
    (went back or jumped by more than the allowed delta) or ``"unexpected"`` (not the counter
    the receiver expected for this cycle).
    """

    def __init__(self, message: str, kind: str, counter: int, reference: int) -> None:
        self.message = message
        self.kind = kind
        self.counter = counter
        self.reference = reference
        if kind == "repeated":
            detail = f"counter {counter} repeats the last accepted counter"
        elif kind == "unexpected":
            detail = f"counter {counter} received, {reference} expected for this cycle"
        else:
            detail = f"counter {counter} out of sequence after last accepted counter {reference}"
        super().__init__(f"{message}: {detail}")


class RangeError(ProtocolError):
    """A signal value outside its range, of the wrong type, or not a defined enumeration value."""

    def __init__(
        self,
        message: str,
        signal: str,
        value: object,
        minimum: float | None = None,
        maximum: float | None = None,
        unit: str = "",
        reason: str = "",
    ) -> None:
        self.message = message
        self.signal = signal
        self.value = value
        self.minimum = minimum
        self.maximum = maximum
        self.unit = unit
        if reason:
            detail = f"{value!r} {reason}"
        else:
            suffix = f" {unit}" if unit else ""
            detail = f"{value!r} is outside [{minimum}, {maximum}]{suffix}"
        super().__init__(f"{message}.{signal}: {detail}")


class FramingError(ProtocolError):
    """A serial-link frame that cannot be decoded.

    ``kind`` is one of ``"cobs"``, ``"length"``, ``"crc"``, ``"id"``, ``"overlong"``.
    """

    def __init__(self, kind: str, detail: str) -> None:
        self.kind = kind
        super().__init__(f"serial frame: {detail}")


class ParameterError(ProtocolError):
    """A parameter-service request that the parameter table forbids (unknown id, read-only)."""


class VersionError(ProtocolError):
    """A peer speaks a protocol version this side cannot work with."""


def _hex_id(arbitration_id: object) -> str:
    return f"0x{arbitration_id:03X}" if isinstance(arbitration_id, int) else repr(arbitration_id)

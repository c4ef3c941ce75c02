"""Conversion of one signal value to its raw integer and back, with range and type checks.

Every check raises RangeError naming the message, signal, limits and the value. Pure computation,
no I/O.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from typing import TypeVar

from .errors import RangeError

E = TypeVar("E", bound=enum.IntEnum)


def int_to_raw(message: str, signal: str, value: object, minimum: int, maximum: int) -> int:
    """``value`` as an integer in ``[minimum, maximum]``."""
    if not isinstance(value, int):
        raise RangeError(message, signal, value, reason="is not an integer")
    if not minimum <= value <= maximum:
        raise RangeError(message, signal, value, minimum, maximum)
    return int(value)


def bool_to_raw(message: str, signal: str, value: object) -> int:
    """``value`` (a bool, or the integer 0 or 1) as 0 or 1."""
    if value is True or value is False or (isinstance(value, int) and value in (0, 1)):
        return int(value)
    raise RangeError(message, signal, value, reason="is not a bool")


def scaled_to_raw(
    message: str,
    signal: str,
    value: object,
    scale: float,
    minimum: int,
    maximum: int,
    unit: str,
) -> int:
    """The raw integer ``round(value / scale)`` of a physical value, range-checked.

    Rounding is Python's ``round`` of ``value / scale``, as cantools does for a DBC signal.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise RangeError(message, signal, value, reason="is not a number")
    try:
        finite = math.isfinite(value)
        raw = round(value / scale) if finite else 0
    except OverflowError:
        # An int beyond the float range, or a quotient that is (1e308 / 0.001): far outside.
        raise RangeError(message, signal, value, minimum * scale, maximum * scale, unit) from None
    if not finite:
        raise RangeError(message, signal, value, reason="is not finite")
    if not minimum <= raw <= maximum:
        raise RangeError(message, signal, value, minimum * scale, maximum * scale, unit)
    return raw


def masked_int_to_raw(message: str, signal: str, value: object, bits: int) -> int:
    """The low ``bits`` bits of an integer: any integer is accepted, the rest is dropped."""
    if not isinstance(value, int):
        raise RangeError(message, signal, value, reason="is not an integer")
    return int(value) & ((1 << bits) - 1)


def wrapped_scaled_to_raw(message: str, signal: str, value: object, scale: float, bits: int) -> int:
    """The raw integer ``round(value / scale)`` wrapped to a two's-complement ``bits``-wide int.

    For a signal that carries its value modulo ``2**bits * scale``: every finite number is
    encoded, however large, as an int32 count wraps. Only a value that is not a finite number
    raises RangeError.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise RangeError(message, signal, value, reason="is not a number")
    try:
        number = float(value)
    except OverflowError:
        raise RangeError(message, signal, value, reason="is beyond the float range") from None
    if not math.isfinite(number):
        raise RangeError(message, signal, value, reason="is not finite")
    quotient = number / scale
    if math.isinf(quotient):
        # Only above ~1e303 scale units; fmod by the span is exact and keeps the congruence.
        quotient = math.fmod(number, (1 << bits) * scale) / scale
    half = 1 << (bits - 1)
    return (round(quotient) + half) % (1 << bits) - half


def enum_to_raw(message: str, signal: str, value: object, enum_type: type[enum.IntEnum]) -> int:
    """The number of an enumeration member (or of an int that is one of its values)."""
    if isinstance(value, int) and not isinstance(value, bool):
        try:
            return int(enum_type(value))
        except ValueError:
            pass
    raise RangeError(message, signal, value, reason=f"is not a {enum_type.__name__}")


def enum_from_raw(message: str, signal: str, raw: int, lookup: Mapping[int, E]) -> E:
    """The member numbered ``raw``; RangeError when the number is not defined."""
    try:
        return lookup[raw]
    except KeyError:
        name = type(next(iter(lookup.values()))).__name__
        raise RangeError(message, signal, raw, reason=f"is not a defined {name}") from None


def members(enum_type: type[E]) -> dict[int, E]:
    """``{number: member}`` of an enumeration, for ``enum_from_raw``."""
    return {int(member): member for member in enum_type}

"""What the motor drivers report: encoder counts and wheel speed, as the protocol carries them.

Pure computation, no I/O, no clock, no globals. Counters are signed 32-bit and wrap around; the
wheel speed travels as a signed 16-bit number of 0.001 rad/s steps, so it is rounded to that
resolution and saturates at +-32.767 rad/s (symmetrically: -32768 is left unused, so a reversed
encoder reports exactly the negative of a forward one). Noise, when asked for, comes from a numpy
Generator the caller seeds, so a noisy run is reproducible.
"""

from __future__ import annotations

import math
from typing import Final, NamedTuple

WHEEL_SPEED_RESOLUTION_RAD_S: Final = 0.001
"""One step of the ENCODER frame's wheel-speed signal."""
WHEEL_SPEED_RAW_LIMIT: Final = 32767
"""The largest magnitude of the signed 16-bit wheel-speed signal, in steps."""

_WRAP = 1 << 32
_HALF = 1 << 31


class EncoderReading(NamedTuple):
    """One sample of both drivers: raw counts and reported wheel speeds."""

    counts_right: int
    counts_left: int
    speed_right_rad_s: float
    speed_left_rad_s: float


def wrap_int32(counts: int) -> int:
    """An integer count as a signed 32-bit counter shows it."""
    return ((counts + _HALF) % _WRAP) - _HALF


def encoder_counts(angle_rad: float, cpr: int, direction: int, start_counts: int = 0) -> int:
    """The counter of an encoder whose wheel has turned `angle_rad` since it read `start_counts`.

    The wheel starts half-way between two edges of the code wheel, and the counter steps by
    `direction` (+1 or -1) at each edge crossed: it shows the angle rounded to the nearest count.
    The edges sit on the wheel, so which way the counter counts does not move them, and the
    rounding error is the same for both directions.
    """
    return wrap_int32(start_counts + direction * math.floor(angle_rad * cpr / math.tau + 0.5))


def wheel_speed_raw(speed_rad_s: float) -> int:
    """A wheel speed as the protocol's signed 16-bit signal: rounded steps, saturated."""
    raw = round(speed_rad_s / WHEEL_SPEED_RESOLUTION_RAD_S)
    return max(-WHEEL_SPEED_RAW_LIMIT, min(WHEEL_SPEED_RAW_LIMIT, raw))


def quantise_wheel_speed(speed_rad_s: float) -> float:
    """A wheel speed as the receiver of the protocol's signal sees it, in rad/s."""
    return wheel_speed_raw(speed_rad_s) * WHEEL_SPEED_RESOLUTION_RAD_S

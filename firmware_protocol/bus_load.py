"""CAN bus load of the control cycle, with worst-case bit stuffing.

A classic data frame with an 11-bit identifier and n data bytes has 34 + 8n bits from start of
frame to the end of the CRC, where a stuff bit can follow every 4 bits after the first (worst
case), then 13 fixed bits (CRC delimiter, ACK slot and delimiter, end of frame, and the 3-bit
interframe space). So ``bits(n) = 47 + 8n + floor((34 + 8n - 1) / 4)``: 135 bits for 8 bytes.

One control cycle is SYNC, one ENCODER per driver and TORQUE. HEARTBEATs (per driver) and the
emulator's TRUE_POSE are amortised per second; COMMAND, PARAM and FAULT frames are event-driven
and not part of the budget. Pure computation, no I/O.
"""

from __future__ import annotations

from typing import NamedTuple

from .messages import MESSAGE_LENGTHS

DEFAULT_HEARTBEAT_RATE_HZ = 10.0
MAX_TRUE_POSE_RATE_HZ = 200.0
LOAD_LIMIT = 0.5
"""The highest load the protocol is designed for (at 1 kHz on 1 Mbit/s)."""


def frame_bits(data_length: int) -> int:
    """Bits of one classic CAN data frame (11-bit id) with worst-case stuffing and the IFS."""
    if not 0 <= data_length <= 8:
        raise ValueError(f"data length {data_length} is outside [0, 8]")
    stuffable = 34 + 8 * data_length
    return stuffable + 13 + (stuffable - 1) // 4


def message_bits(message: str) -> int:
    """``frame_bits`` of a protocol message by name, e.g. ``"ENCODER"``."""
    return frame_bits(MESSAGE_LENGTHS[message])


def cycle_bits(drivers: int = 2) -> int:
    """Bits of one control cycle: SYNC, one ENCODER per driver, TORQUE."""
    return message_bits("SYNC") + drivers * message_bits("ENCODER") + message_bits("TORQUE")


class BusLoad(NamedTuple):
    """The bus load of the control traffic at one rate and bit rate."""

    control_rate_hz: float
    bitrate_bit_s: float
    cycle_bits: int
    background_bit_s: float
    """HEARTBEATs and TRUE_POSE, per second."""
    total_bit_s: float
    load: float
    """Fraction of the bit rate, 0..1."""


def bus_load(
    control_rate_hz: float,
    bitrate_bit_s: float,
    *,
    drivers: int = 2,
    heartbeat_rate_hz: float = DEFAULT_HEARTBEAT_RATE_HZ,
    true_pose_rate_hz: float = MAX_TRUE_POSE_RATE_HZ,
) -> BusLoad:
    """Load of the control cycle at ``control_rate_hz`` plus heartbeats and true pose.

    TRUE_POSE goes at most once per cycle; pass ``true_pose_rate_hz=0`` for a real robot.
    """
    bits = cycle_bits(drivers)
    pose_rate_hz = min(true_pose_rate_hz, control_rate_hz)
    background = (drivers * heartbeat_rate_hz + pose_rate_hz) * message_bits("ENCODER")
    total = control_rate_hz * bits + background
    return BusLoad(control_rate_hz, bitrate_bit_s, bits, background, total, total / bitrate_bit_s)


TABLE_RATES_HZ = (200.0, 500.0, 1000.0)
TABLE_BITRATES_BIT_S = (500_000.0, 1_000_000.0)


def load_table() -> str:
    """The bus-load table of PROTOCOL.md (Markdown), emulator and robot columns."""
    lines = [
        "| control rate | bit rate | bits/cycle | load, emulator (with TRUE_POSE) | load, robot |",
        "|---|---|---|---|---|",
    ]
    for rate in TABLE_RATES_HZ:
        for bitrate in TABLE_BITRATES_BIT_S:
            emulator = bus_load(rate, bitrate)
            robot = bus_load(rate, bitrate, true_pose_rate_hz=0.0)
            lines.append(
                f"| {rate:.0f} Hz | {bitrate / 1000:.0f} kbit/s | {emulator.cycle_bits} "
                f"| {emulator.load:.2%} | {robot.load:.2%} |"
            )
    return "\n".join(lines)

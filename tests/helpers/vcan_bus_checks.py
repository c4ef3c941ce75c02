"""Checks of a candump capture against the DBC: decoding, E2E CRCs, the drivers' watchdog faults.

Pure computation, no I/O: captured frames and a cantools database in, findings out. The CRC is
recomputed with cantools' AUTOSAR helper, not the project's codec, so the two implementations
check each other.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from cantools.autosar.end_to_end import compute_profile2_crc
from cantools.database.can import Database

from firmware_protocol import DriverState, FaultCode
from firmware_protocol.e2e import data_id
from firmware_protocol.ids import TORQUE_ID, encoder_id, fault_id, heartbeat_id
from tests.helpers.candump import CandumpFrame


def e2e_ids(node_ids: Sequence[int]) -> frozenset[int]:
    """The identifiers whose frames carry an AUTOSAR Profile 2 CRC and counter."""
    return frozenset((TORQUE_ID, *(encoder_id(node) for node in node_ids)))


@dataclass(frozen=True)
class DecodeReport:
    """What decoding a capture found: frames per message name, and every problem, named."""

    frames_by_message: dict[str, int]
    problems: list[str]


def decode_capture(
    frames: Sequence[CandumpFrame], database: Database, protected_ids: frozenset[int]
) -> DecodeReport:
    """Decodes every frame with `database`; checks the length, and the CRC of protected ids."""
    counts: Counter[str] = Counter()
    problems: list[str] = []
    for number, frame in enumerate(frames, start=1):
        where = f"frame {number} ({frame.timestamp_s:.6f} 0x{frame.can_id:03X}#{frame.data.hex()})"
        if frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame or frame.is_fd:
            problems.append(f"{where}: not a classic 11-bit data frame")
            continue
        try:
            message = database.get_message_by_frame_id(frame.can_id)
        except KeyError:
            problems.append(f"{where}: identifier not in the DBC")
            continue
        if len(frame.data) != message.length:
            problems.append(
                f"{where}: {message.name} has {len(frame.data)} bytes, the DBC says "
                f"{message.length}"
            )
            continue
        try:
            message.decode(frame.data, decode_choices=False)
        except Exception as error:  # cantools raises several types; any is a finding here
            problems.append(f"{where}: {message.name} does not decode: {error}")
            continue
        if frame.can_id in protected_ids:
            expected = compute_profile2_crc(frame.data, data_id(frame.can_id, frame.data[1] & 0x0F))
            if expected != frame.data[0]:
                problems.append(
                    f"{where}: {message.name} CRC 0x{frame.data[0]:02X}, expected 0x{expected:02X}"
                )
                continue
        counts[message.name] += 1
    return DecodeReport(dict(counts), problems)


@dataclass(frozen=True)
class WatchdogFault:
    """How long after the last TORQUE frame a driver reported its watchdog fault, in seconds;
    None where the capture has no such frame."""

    node_id: int
    fault_frame_s: float | None
    fault_code: int | None
    heartbeat_fault_s: float | None


def watchdog_faults(
    frames: Sequence[CandumpFrame], database: Database, node_ids: Sequence[int]
) -> tuple[float, list[WatchdogFault]]:
    """The time of the last TORQUE frame, and each driver's first FAULT frame and first
    HEARTBEAT in state FAULT after it, as delays from it."""
    torque_times = [f.timestamp_s for f in frames if f.can_id == TORQUE_ID]
    if not torque_times:
        raise ValueError("the capture has no TORQUE frame")
    last_torque_s = max(torque_times)
    after = [f for f in frames if f.timestamp_s > last_torque_s]
    found = []
    for node in node_ids:
        fault = next((f for f in after if f.can_id == fault_id(node)), None)
        code = None if fault is None else signal_int(database, fault, "fault_code")
        heartbeat = next(
            (
                f
                for f in after
                if f.can_id == heartbeat_id(node)
                and signal_int(database, f, "state") == DriverState.FAULT
            ),
            None,
        )
        found.append(
            WatchdogFault(
                node_id=node,
                fault_frame_s=None if fault is None else fault.timestamp_s - last_torque_s,
                fault_code=code,
                heartbeat_fault_s=None
                if heartbeat is None
                else heartbeat.timestamp_s - last_torque_s,
            )
        )
    return last_torque_s, found


def signal_int(database: Database, frame: CandumpFrame, signal: str) -> int:
    """The raw integer value of one signal of a frame the DBC knows."""
    values = database.get_message_by_frame_id(frame.can_id).decode(frame.data, decode_choices=False)
    assert isinstance(values, dict), values
    value = values[signal]
    if not isinstance(value, int | float):
        raise TypeError(f"signal {signal} of 0x{frame.can_id:03X} decoded to {value!r}")
    return int(value)


WATCHDOG_CODE = int(FaultCode.WATCHDOG)

"""The capture checks the host runs on the guest's candump logs, on frames made here."""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest
from cantools.database.can import Database

from firmware_protocol import DriverState, FaultCode, Frame
from firmware_protocol.messages import Fault, Heartbeat, Sync, Torque
from tests.helpers.candump import CandumpFrame
from tests.helpers.vcan_bus_checks import WATCHDOG_CODE, decode_capture, e2e_ids, watchdog_faults

DBC_PATH = Path(__file__).resolve().parents[2] / "firmware_protocol" / "afsmc_drive.dbc"


@pytest.fixture(scope="module")
def dbc() -> Database:
    database = cantools.database.load_file(str(DBC_PATH))
    assert isinstance(database, Database)
    return database


def captured(timestamp_s: float, frame: Frame) -> CandumpFrame:
    return CandumpFrame(
        timestamp_s=timestamp_s,
        channel="vcan0",
        can_id=frame.arbitration_id,
        data=frame.data,
        dlc=len(frame.data),
        is_extended_id=False,
    )


def test_good_frames_decode_and_are_counted_by_message(dbc: Database) -> None:
    frames = [captured(1.0, Sync(7).encode()), captured(1.001, Torque(7, 0.25, -0.1).encode())]
    report = decode_capture(frames, dbc, e2e_ids((1, 2)))
    assert report.problems == []
    assert report.frames_by_message == {"SYNC": 1, "TORQUE": 1}


def test_a_flipped_bit_unknown_id_and_wrong_length_are_each_named(dbc: Database) -> None:
    torque = Torque(3, 1.234, -0.5).encode()
    flipped = Frame(
        torque.arbitration_id, torque.data[:2] + bytes([torque.data[2] ^ 1]) + torque.data[3:]
    )
    frames = [
        captured(1.0, flipped),
        captured(1.1, Frame(0x555, b"\x00")),
        captured(1.2, Frame(0x001, b"\x00\x00")),
    ]
    problems = decode_capture(frames, dbc, e2e_ids((1, 2))).problems
    assert len(problems) == 3, problems
    assert "TORQUE CRC" in problems[0]
    assert "identifier not in the DBC" in problems[1]
    assert "SYNC has 2 bytes, the DBC says 1" in problems[2]


def test_watchdog_faults_are_timed_from_the_last_torque_frame(dbc: Database) -> None:
    fault = Fault(2, FaultCode.WATCHDOG, DriverState.ENABLED, detail=100).encode()
    in_fault = Heartbeat(2, DriverState.FAULT, FaultCode.WATCHDOG).encode()
    frames = [
        captured(10.0, Torque(1, 0.0, 0.0).encode()),
        captured(10.02, Torque(2, 0.0, 0.0).encode()),
        captured(10.125, fault),
        captured(10.126, in_fault),
    ]
    last_torque_s, faults = watchdog_faults(frames, dbc, (1, 2))
    assert last_torque_s == 10.02
    assert faults[0].fault_frame_s is None and faults[0].heartbeat_fault_s is None
    assert faults[1].fault_code == WATCHDOG_CODE
    assert faults[1].fault_frame_s == pytest.approx(0.105)
    assert faults[1].heartbeat_fault_s == pytest.approx(0.106)

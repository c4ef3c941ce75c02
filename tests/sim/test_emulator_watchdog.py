"""The drivers' watchdog (PROTOCOL.md 5.1): only accepted TORQUE frames feed it."""

from __future__ import annotations

import time
import uuid

import pytest

from afsmc_hil.transport import open_transport
from firmware_protocol import (
    Command,
    CommandCode,
    DriverState,
    Fault,
    FaultCode,
    Frame,
    Torque,
    decode,
    read_request,
    write_request,
)
from sim_device.emulator import RobotEmulator
from tests.helpers.emulator_rig import (
    LEFT,
    RIGHT,
    Host,
    config,
    faults_of,
    heartbeats,
    lockstep_host,
)

PERIOD_MS = 5  # paper-circle runs at 200 Hz


def _run_until_fault(host: Host, between_syncs: list[Frame] | None = None) -> Fault:
    """SYNCs (and `between_syncs` after each) until the left driver reports a FAULT."""
    for _ in range(100):
        faults = faults_of(host.sync(), LEFT)
        if faults:
            return faults[0]
        for frame in between_syncs or []:
            host.send(frame)
    raise AssertionError("the watchdog never expired")


@pytest.mark.parametrize("timeout_ms", [25, 7, 13])
def test_watchdog_expires_at_its_timeout_after_the_last_accepted_torque(timeout_ms: int) -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "watchdog_timeout_ms", timeout_ms)
        host.enable()  # ENABLE, SYNC 0 at t = 0, TORQUE 0: fed at 0 ms
        host.cycles(3, (0.2, 0.2))  # fed last by TORQUE 3, at 15 ms
        fault = _run_until_fault(host)
        driver = host.emulator.drivers[LEFT]
    fed_ms = 3 * PERIOD_MS
    assert (fault.fault_code, fault.previous_state) == (FaultCode.WATCHDOG, DriverState.ENABLED)
    assert fault.detail == timeout_ms
    # Events split the physics substeps, so it expires on the millisecond.
    assert fault.uptime_ms == fed_ms + timeout_ms
    assert (driver.state, driver.fault_code) == (DriverState.FAULT, FaultCode.WATCHDOG)
    assert (driver.applied_torque_nm, driver.commanded_torque_nm) == (0.0, 0.0)
    assert driver.counters.watchdog_expiries == 1


def test_watchdog_expiry_is_followed_by_a_heartbeat_in_fault() -> None:
    with lockstep_host() as host:
        host.enable()
        for _ in range(10):
            received = host.sync()
            if faults_of(received, LEFT):
                break
    [heartbeat] = heartbeats(received, LEFT)
    assert (heartbeat.state, heartbeat.fault_code) == (DriverState.FAULT, FaultCode.WATCHDOG)


def test_enable_starts_the_watchdog_without_any_torque_frame() -> None:
    with lockstep_host() as host:
        host.command(LEFT, CommandCode.ENABLE)  # at t = 0, then SYNCs only
        fault = _run_until_fault(host)
    assert (fault.detail, fault.uptime_ms) == (25, 25)


def test_sync_and_parameter_traffic_do_not_feed_the_watchdog() -> None:
    with lockstep_host() as host:
        host.enable()  # fed at 0 ms
        chatter = [
            read_request(LEFT, "watchdog_timeout_ms").encode(),
            write_request(LEFT, "torque_limit_nm", 1.0).encode(),  # refused while ENABLED
            read_request(LEFT, "uptime_ms").encode(),
            Command(RIGHT, CommandCode.DISABLE).encode(),
        ]
        fault = _run_until_fault(host, chatter)
        answered = host.emulator.drivers[LEFT].counters.param_requests
    assert (fault.detail, fault.uptime_ms) == (25, 25)
    assert answered == 4 * 3  # after SYNC 1 to 4


def test_rejected_torque_frames_do_not_feed_the_watchdog() -> None:
    with lockstep_host() as host:
        host.enable()  # TORQUE 0 accepted at 0 ms
        good = Torque(1, 0.1, 0.1).encode()
        bad_crc = Frame(good.arbitration_id, bytes([good.data[0] ^ 0xFF]) + good.data[1:])
        stale = Torque(0, 0.1, 0.1).encode()  # the counter of a past cycle
        fault = _run_until_fault(host, [bad_crc, stale])
        e2e = host.emulator.drivers[LEFT].torque_e2e
    assert (fault.detail, fault.uptime_ms) == (25, 25)
    assert e2e.accepted == 1
    assert (e2e.crc, e2e.unexpected) == (4, 4)  # after SYNC 1 to 4


def test_clear_faults_then_enable_recovers_from_a_watchdog_fault() -> None:
    with lockstep_host() as host:
        host.enable()
        _run_until_fault(host)
        assert faults_of(host.command(LEFT, CommandCode.ENABLE)) == []  # ignored in FAULT
        [cleared] = heartbeats(host.command(LEFT, CommandCode.CLEAR_FAULTS), LEFT)
        assert (cleared.state, cleared.fault_code) == (DriverState.IDLE, FaultCode.NONE)
        host.enable()
        host.cycles(10, (0.1, 0.1))
        driver = host.emulator.drivers[LEFT]
    assert driver.state is DriverState.ENABLED
    assert driver.applied_torque_nm == pytest.approx(0.1)


@pytest.mark.wallclock
def test_watchdog_expires_on_the_wall_clock_in_real_time() -> None:
    channel = f"sim-{uuid.uuid4()}"
    host = open_transport("virtual", channel)
    device = open_transport("virtual", channel)
    emulator = RobotEmulator(device, config(), lockstep=False)
    try:
        with emulator:
            host.send(Command(LEFT, CommandCode.ENABLE).encode())
            sent_s = time.monotonic()
            fault = None
            while fault is None and time.monotonic() < sent_s + 2.0:
                frame = host.recv(0.5)
                message = decode(frame) if frame is not None else None
                if isinstance(message, Fault):
                    fault = message
            elapsed_s = time.monotonic() - sent_s
    finally:
        host.close()
        device.close()
    assert fault is not None and fault.fault_code is FaultCode.WATCHDOG
    assert fault.detail == 25
    assert 0.025 <= elapsed_s < 0.5

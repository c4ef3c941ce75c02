"""In real time the emulator takes each frame at the time it arrived on the bus, not at the time
its thread got to it: a late wake-up of that thread does not starve the drivers' watchdogs."""

from __future__ import annotations

import threading
import time
import uuid

import pytest

from afsmc_hil.transport import CanTransport, open_transport
from firmware_protocol import (
    Command,
    CommandCode,
    DriverState,
    Fault,
    Message,
    ParamResponse,
    Sync,
    Torque,
    write_request,
)
from sim_device.emulator import RobotEmulator
from tests.helpers.emulator_rig import (
    LEFT,
    RIGHT,
    config,
    received_for,
    received_now,
    received_until,
)

pytestmark = pytest.mark.wallclock

WATCHDOG_MS = 200
"""Forty periods of the host's 200 Hz: a loaded machine that holds up the host's own thread
for tens of milliseconds does not starve the watchdog by itself."""
STALL_S = 0.6  # three watchdog timeouts
CYCLES = 320  # 1.6 s of SYNC + TORQUE at 200 Hz, the stall in the middle


def test_frames_that_came_in_time_feed_the_watchdog_though_the_emulator_was_late() -> None:
    channel = f"sim-{uuid.uuid4()}"
    host = open_transport("virtual", channel)
    device = open_transport("virtual", channel)
    emulator = RobotEmulator(device, config(), lockstep=False)
    faults: list[Fault] = []
    try:
        with emulator:
            for tag, node in enumerate((LEFT, RIGHT), start=1):
                host.send(write_request(node, "watchdog_timeout_ms", WATCHDOG_MS, tag).encode())
            answers = received_until(host, lambda got: _answers(got) == 2)
            assert _answers(answers) == 2
            host.send(Command(0, CommandCode.ENABLE).encode())
            stall = threading.Thread(target=_hold, args=(emulator, STALL_S))
            start = time.monotonic()
            for k in range(CYCLES):
                if k == CYCLES // 4:
                    stall.start()
                host.send(Sync(k & 0xFF).encode())
                host.send(Torque(k & 0x0F, 0.0, 0.0).encode())
                faults += [m for m in received_now(host) if isinstance(m, Fault)]
                time.sleep(max(0.0, start + (k + 1) * 0.005 - time.monotonic()))
            stall.join()
            host.send(Command(0, CommandCode.DISABLE).encode())  # before the watchdog expires
            faults += [m for m in received_for(host, 0.05) if isinstance(m, Fault)]
            drivers = emulator.drivers
    finally:
        host.close()
        device.close()
    assert faults == []
    assert [drivers[node].state for node in (LEFT, RIGHT)] == [DriverState.IDLE] * 2
    assert all(drivers[node].counters.watchdog_expiries == 0 for node in (LEFT, RIGHT))


def _answers(messages: list[Message]) -> int:
    return sum(isinstance(m, ParamResponse) for m in messages)


def _hold(emulator: RobotEmulator, seconds: float) -> None:
    """Keep the emulator's thread from handling anything for `seconds`, as a stalled CPU
    would; the frames sent meanwhile wait on the bus."""
    with emulator._lock:
        time.sleep(seconds)


def test_the_virtual_bus_gives_arrival_times_on_the_host_clock() -> None:
    channel = f"sim-{uuid.uuid4()}"
    sender = open_transport("virtual", channel)
    receiver = open_transport("virtual", channel)
    try:
        assert isinstance(receiver, CanTransport)
        before = time.time()
        sender.send(Sync(1).encode())
        after = time.time()
        time.sleep(0.05)
        assert receiver.recv(1.0) is not None
        stamp = receiver.rx_timestamp_s
    finally:
        sender.close()
        receiver.close()
    assert stamp is not None and before <= stamp <= after  # when sent, not read 0.05 s later

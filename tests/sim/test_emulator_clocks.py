"""The emulator in lockstep, pumped from the host's thread or in its own, and in real time."""

from __future__ import annotations

import os
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pytest

from afsmc_hil.config.emulation import Disturbance, DisturbanceProfile
from afsmc_hil.transport import CanTransport, open_transport
from firmware_protocol import (
    Command,
    CommandCode,
    DriverState,
    Encoder,
    Heartbeat,
    Message,
    Sync,
    Torque,
    TruePose,
    decode,
)
from sim_device.emulator import EmulatorConfig, RobotEmulator
from sim_device.lockstep import PumpedTransport, frame_pipe
from tests.helpers.emulator_rig import (
    LEFT,
    RIGHT,
    config,
    heartbeats,
    received_for,
    received_now,
    received_until,
    scenario,
)

pytestmark = pytest.mark.wallclock


@contextmanager
def virtual_pair() -> Iterator[tuple[CanTransport, CanTransport]]:
    """Two CanTransports on one fresh `virtual` channel: (host, device)."""
    channel = f"sim-{uuid.uuid4()}"
    host, device = open_transport("virtual", channel), open_transport("virtual", channel)
    assert isinstance(host, CanTransport) and isinstance(device, CanTransport)
    try:
        yield host, device
    finally:
        host.close()
        device.close()


def test_a_pumped_host_transport_runs_a_lockstep_cycle_in_one_thread() -> None:
    with virtual_pair() as (host_end, device_end):
        emulator = RobotEmulator(device_end, config(), lockstep=True)
        link = PumpedTransport(host_end, emulator.service)
        boot = received_now(link)
        link.send(Command(0, CommandCode.ENABLE).encode())
        assert [h.state for h in heartbeats(received_now(link))] == [DriverState.ENABLED] * 2
        for k in range(50):
            link.send(Sync(k).encode())
            replies = []
            while (frame := link.recv(0.01)) is not None:
                replies.append(decode(frame))
            cycle = [type(m) for m in replies if not isinstance(m, Heartbeat)]
            assert cycle == [Encoder, Encoder, TruePose]
            assert {m.counter for m in replies if isinstance(m, Encoder)} == {k & 0xF}
            link.send(Torque(k & 0xF, 0.1, 0.1).encode())
        started_s = time.monotonic()
        assert link.recv(5.0) is None  # nothing pending: no wait in lockstep
        assert time.monotonic() - started_s < 0.5
        assert emulator.drivers[LEFT].torque_e2e.accepted == 50
        assert emulator.time_s == pytest.approx(49 * 0.005)
        assert link.rejected == 0
    assert len(heartbeats(boot)) == 4


def test_a_frame_pipe_carries_a_lockstep_run_like_a_bus() -> None:
    host_end, device_end = frame_pipe()
    emulator = RobotEmulator(device_end, config(), lockstep=True)
    link = PumpedTransport(host_end, emulator.service)
    received_now(link)
    link.send(Command(0, CommandCode.ENABLE).encode())
    received_now(link)
    for k in range(10):
        link.send(Sync(k).encode())
        assert len(received_now(link)) == 3
        link.send(Torque(k & 0xF, 0.2, 0.2).encode())
    link.close()
    device_end.close()
    assert emulator.drivers[RIGHT].state is DriverState.ENABLED
    assert emulator.true_pose[0] > 0.2


def test_a_lockstep_emulator_serves_from_its_own_thread() -> None:
    with virtual_pair() as (host, device), RobotEmulator(device, config(), lockstep=True) as emu:
        assert len(heartbeats(received_until(host, lambda got: len(got) >= 4))) == 4
        host.send(Sync(0).encode())
        replies = []
        for _ in range(3):
            frame = host.recv(2.0)
            assert frame is not None
            replies.append(decode(frame))
        assert [type(m) for m in replies] == [Encoder, Encoder, TruePose]
        assert emu.time_s == 0.0  # virtual time only moves with SYNC
        emu.stop()
        emu.stop()  # a second stop is harmless


def _thread_of(emulator: RobotEmulator) -> int | None:
    return emulator.thread_id


def test_an_emulator_thread_on_cpus_the_system_refuses_is_an_error_and_not_left_running() -> None:
    with virtual_pair() as (host, device):
        emulator = RobotEmulator(device, config(), lockstep=False)
        with pytest.raises(OSError):
            emulator.start({4095})
        with pytest.raises(ValueError):
            emulator.start({-1})
        assert _thread_of(emulator) is None
        assert not [t for t in threading.enumerate() if t.name == "afsmc-sim emulator"]
        assert received_for(host, 0.2) == []  # it sent nothing either
        cpu = min(os.sched_getaffinity(0))
        emulator.start({cpu})  # and it can start again
        try:
            thread = _thread_of(emulator)
            assert thread is not None
            assert os.sched_getaffinity(thread) == {cpu}
            assert heartbeats(received_until(host, bool))
        finally:
            emulator.stop()


def _heartbeats_from_both(state: DriverState | None = None) -> Callable[[list[Message]], bool]:
    """A `received_until` condition: a HEARTBEAT from each driver (in `state`, if given)."""

    def done(got: list[Message]) -> bool:
        heard = {h.node_id for h in heartbeats(got) if state is None or h.state is state}
        return heard == {LEFT, RIGHT}

    return done


def _encoders_from_both(got: list[Message]) -> bool:
    return {m.node_id for m in got if isinstance(m, Encoder)} == {LEFT, RIGHT}


def test_a_real_time_emulator_follows_the_wall_clock() -> None:
    push = Disturbance(force_n=DisturbanceProfile(constant=-0.5))  # forward, no torque needed
    emulator_config: EmulatorConfig = config(scenario(disturbance=push))
    with virtual_pair() as (host, device):
        emulator = RobotEmulator(device, emulator_config, lockstep=False)
        started_s = time.monotonic()
        with emulator:
            # Timed from the power-on HEARTBEATs: however late a loaded machine starts the
            # thread, the emulator's time runs from then on.
            received = received_until(host, _heartbeats_from_both())
            powered_s = time.monotonic()
            received += received_for(host, 0.35)
            host.send(Sync(9).encode())
            received += received_until(host, _encoders_from_both)
            elapsed_s = time.monotonic() - started_s
            since_power_on_s = time.monotonic() - powered_s
            x_m = emulator.true_pose[0]
            emulator_s = emulator.time_s
    for node_id in (LEFT, RIGHT):
        periodic = [h for h in heartbeats(received, node_id) if h.state is DriverState.IDLE]
        assert 3 <= len(periodic) <= 5  # at boot, then every 100 ms
    assert _encoders_from_both(received)
    assert since_power_on_s - 0.1 < emulator_s <= elapsed_s + 0.01
    # x = x0 + a t^2 / 2 with a = 0.5 N / M_v: it moved as far as the time it ran.
    m_v = emulator_config.plant.translational_inertia_kg
    assert x_m - 0.2 == pytest.approx(0.5 / m_v * emulator_s**2 / 2, rel=0.1)


BOOT_S = 1.0
"""The longest BOOT a driver may have: a host late by half of it still sees it booting."""


def test_in_real_time_a_driver_stays_in_boot_for_its_boot_duration() -> None:
    with virtual_pair() as (host, device):
        emulator = RobotEmulator(device, config(boot_duration_s=BOOT_S), lockstep=False)
        with emulator:
            early = received_until(host, _heartbeats_from_both())  # at power-on
            early += received_for(host, 0.2)
            host.send(Sync(0).encode())
            early += received_for(host, 0.2)
            late = received_until(host, _heartbeats_from_both(DriverState.IDLE))
            host.send(Sync(1).encode())
            late += received_until(host, _encoders_from_both)
    assert {h.state for h in heartbeats(early)} == {DriverState.BOOT}
    assert not [m for m in early if isinstance(m, Encoder)]  # BOOT does not answer SYNC
    assert [h.state for h in heartbeats(late)][-2:] == [DriverState.IDLE] * 2
    assert {m.node_id for m in late if isinstance(m, Encoder)} == {LEFT, RIGHT}

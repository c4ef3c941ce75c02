"""In lockstep the frame faults (drop, corrupt, latency) apply from the first SYNC on: before it
no virtual time passes, and a host sends its first SYNC only once it has the drivers' heartbeats
and its parameter answers. In real time they apply from power-on."""

from __future__ import annotations

import dataclasses
import uuid

import pytest

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.config.emulation import Faults
from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.transport import open_transport
from firmware_protocol import DriverState, Encoder, Heartbeat, ParamStatus, Sync
from sim_device.emulator import EmulatorCounters, RobotEmulator
from tests.helpers.emulator_rig import (
    LEFT,
    RIGHT,
    config,
    encoders,
    heartbeats,
    lockstep_host,
    received_now,
)
from tests.helpers.waiting import wait_until


@pytest.mark.parametrize(
    "knobs",
    [Faults(latency_s=0.002), Faults(drop_probability=1.0), Faults(corrupt_probability=1.0)],
    ids=["latency", "drop", "corrupt"],
)
def test_before_the_first_sync_frames_go_out_at_once_and_untouched(knobs: Faults) -> None:
    with lockstep_host(config(faults=knobs)) as host:
        boot = host.last
        answer = host.read(RIGHT, "node_id")
        before = host.emulator.counters
        host.send(Sync(0))
        host.frames()
        after = host.emulator.counters
    assert [(h.node_id, h.state) for h in heartbeats(boot)] == [
        (LEFT, DriverState.BOOT),
        (LEFT, DriverState.IDLE),
        (RIGHT, DriverState.BOOT),
        (RIGHT, DriverState.IDLE),
    ]
    assert (answer.status, answer.value) == (ParamStatus.OK, RIGHT)
    assert _injected(before) == 0
    assert _injected(after) > 0


def test_from_the_first_sync_on_the_faults_apply_in_lockstep() -> None:
    with lockstep_host(config(faults=Faults(latency_s=0.002))) as host:
        first = encoders(host.sync())  # SYNC 0's replies are due at 2 ms: with SYNC 1
        second = encoders(host.sync())
        delayed = host.emulator.counters.tx_delayed
    assert first == {}
    assert {e.counter for e in second.values()} == {0}
    assert delayed == 4  # two ENCODERs of each SYNC
    with lockstep_host(config(faults=Faults(drop_probability=1.0))) as host:
        replies = host.sync()
        counters = host.emulator.counters
    assert encoders(replies) == {}
    assert counters.rx_dropped == 1  # SYNC 0 itself


@pytest.mark.wallclock
def test_in_real_time_the_frame_faults_apply_from_power_on() -> None:
    channel = f"sim-{uuid.uuid4()}"
    host = open_transport("virtual", channel)
    device = open_transport("virtual", channel)
    emulator = RobotEmulator(device, config(faults=Faults(drop_probability=1.0)), lockstep=False)
    try:
        with emulator:
            assert wait_until(lambda: emulator.counters.tx_dropped >= 4)  # the boot heartbeats
            host.send(Sync(0).encode())
            assert wait_until(lambda: emulator.counters.rx_dropped >= 1)
            received = received_now(host)
        counters = emulator.counters
    finally:
        host.close()
        device.close()
    assert not [m for m in received if isinstance(m, Heartbeat | Encoder)]
    assert counters.tx_dropped >= 4  # the boot heartbeats
    assert counters.rx_dropped == 1


def _injected(counters: EmulatorCounters) -> int:
    return (
        counters.rx_dropped
        + counters.rx_corrupted
        + counters.tx_dropped
        + counters.tx_corrupted
        + counters.tx_delayed
    )


def _daemon_states(knobs: Faults, seed: int, **loop: float) -> tuple[list[str], EmulatorCounters]:
    """The states of a lockstep daemon run on the paper circle, and what the emulator injected."""
    daemon_config = config_for_scenario("paper-circle", loop={"duration_s": 0.5, **loop})
    daemon_config = dataclasses.replace(
        daemon_config, scenario=dataclasses.replace(daemon_config.scenario, seed=seed)
    )
    reports: list[str] = []
    emulators: list[RobotEmulator] = []
    run = run_on_emulator(
        daemon_config,
        faults=knobs,
        link="pipe",
        report=reports.append,
        before_run=lambda _daemon, emulator: emulators.append(emulator),
    )
    states = [line.split(":")[0] for line in reports]
    assert states[-1] == run.result.state.value
    return states, emulators[0].counters


def test_a_lockstep_daemon_with_latency_gets_through_start_up_into_running() -> None:
    # Any latency holds each ENCODER back to the next SYNC, which the daemon counts as a miss
    # every cycle: only a miss limit above the run's length lets it run on.
    states, counters = _daemon_states(Faults(latency_s=0.002), seed=0, miss_limit=1000)
    assert DaemonState.RUNNING.value in states, states
    assert counters.syncs > 100
    assert counters.tx_delayed > 2 * counters.syncs  # both ENCODERs of every SYNC, and more


@pytest.mark.parametrize("seed", [1, 3, 4])
def test_a_lockstep_daemon_with_lost_frames_gets_through_start_up_into_running(seed: int) -> None:
    # 10 % of frames lost each way lose about one ENCODER in five: the miss limit is raised so
    # that a run of three in a row does not end it early.
    states, counters = _daemon_states(Faults(drop_probability=0.1), seed, miss_limit=10)
    assert DaemonState.RUNNING.value in states, states
    assert counters.syncs > 100
    assert counters.rx_dropped > 5
    assert counters.tx_dropped > 5

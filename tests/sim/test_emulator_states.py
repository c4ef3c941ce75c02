"""The emulated drivers follow the state machine and heartbeat rules of PROTOCOL.md section 5."""

from __future__ import annotations

import math

from firmware_protocol import CommandCode, DriverState, FaultCode, ParamStatus
from tests.helpers.emulator_rig import LEFT, RIGHT, encoders, faults_of, heartbeats, lockstep_host


def test_power_on_sends_a_boot_then_an_idle_heartbeat_per_driver_before_any_sync() -> None:
    with lockstep_host() as host:
        boot = host.last
        assert host.sync_index == 0
    for node_id in (LEFT, RIGHT):
        assert [h.state for h in heartbeats(boot, node_id)] == [DriverState.BOOT, DriverState.IDLE]
    assert {h.wheel_side.name for h in heartbeats(boot)} == {"LEFT", "RIGHT"}


def test_heartbeats_come_every_heartbeat_period_of_virtual_time() -> None:
    with lockstep_host() as host:  # 200 Hz: SYNC k is at k * 5 ms
        received = host.cycles(41)  # t = 0 .. 200 ms
    for node_id in (LEFT, RIGHT):
        assert [h.state for h in heartbeats(received, node_id)] == [DriverState.IDLE] * 2


def test_a_shorter_heartbeat_period_takes_effect() -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "heartbeat_period_ms", 20)
        received = host.cycles(21)  # 100 ms
    assert len(heartbeats(received, LEFT)) == 5
    assert len(heartbeats(received, RIGHT)) == 1


def test_enable_and_disable_move_between_idle_and_enabled_with_a_heartbeat_each() -> None:
    with lockstep_host() as host:
        enabled = host.command(LEFT, CommandCode.ENABLE)
        assert [(h.node_id, h.state) for h in heartbeats(enabled)] == [(LEFT, DriverState.ENABLED)]
        assert encoders(host.sync())[LEFT].enabled
        disabled = host.command(LEFT, CommandCode.DISABLE)
        assert [h.state for h in heartbeats(disabled)] == [DriverState.IDLE]
        assert not encoders(host.sync())[LEFT].enabled


def test_a_broadcast_command_reaches_both_drivers_and_another_node_id_neither() -> None:
    with lockstep_host() as host:
        assert heartbeats(host.command(7, CommandCode.ENABLE)) == []
        both = host.command(0, CommandCode.ENABLE)
    assert {(h.node_id, h.state) for h in heartbeats(both)} == {
        (LEFT, DriverState.ENABLED),
        (RIGHT, DriverState.ENABLED),
    }


def test_ignored_commands_still_answer_with_a_heartbeat() -> None:
    with lockstep_host() as host:
        for command in (CommandCode.DISABLE, CommandCode.CLEAR_FAULTS):
            [heartbeat] = heartbeats(host.command(LEFT, command))
            assert heartbeat.state is DriverState.IDLE
        host.enable()
        for command in (CommandCode.ENABLE, CommandCode.REBOOT, CommandCode.SAVE_PARAMETERS):
            [heartbeat] = heartbeats(host.command(LEFT, command))
            assert heartbeat.state is DriverState.ENABLED


def test_emergency_stop_faults_at_once_and_clear_faults_recovers() -> None:
    with lockstep_host() as host:
        host.enable()
        host.cycles(2, (0.3, 0.3))
        stopped = host.command(LEFT, CommandCode.EMERGENCY_STOP)
        [fault] = faults_of(stopped, LEFT)
        assert (fault.fault_code, fault.previous_state) == (
            FaultCode.EMERGENCY_STOP,
            DriverState.ENABLED,
        )
        assert [h.fault_code for h in heartbeats(stopped, LEFT)] == [FaultCode.EMERGENCY_STOP]
        assert host.emulator.drivers[LEFT].applied_torque_nm == 0.0
        assert host.emulator.drivers[RIGHT].state is DriverState.ENABLED
        assert encoders(host.sync())[LEFT].fault
        assert faults_of(host.command(LEFT, CommandCode.EMERGENCY_STOP)) == []  # once per code
        [heartbeat] = heartbeats(host.command(LEFT, CommandCode.CLEAR_FAULTS), LEFT)
        assert (heartbeat.state, heartbeat.fault_code) == (DriverState.IDLE, FaultCode.NONE)


def test_emergency_stop_from_idle_is_reported_with_idle_as_the_previous_state() -> None:
    with lockstep_host() as host:
        [fault] = faults_of(host.command(0, CommandCode.EMERGENCY_STOP), RIGHT)
    assert (fault.fault_code, fault.previous_state) == (FaultCode.EMERGENCY_STOP, DriverState.IDLE)


def test_reboot_restarts_the_driver_and_its_position_count() -> None:
    with lockstep_host() as host:
        host.enable()
        host.cycles(40, (0.2, 0.2))
        before = encoders(host.sync())
        assert before[LEFT].position_counts > 1000
        host.command(0, CommandCode.DISABLE)
        rebooted = host.command(LEFT, CommandCode.REBOOT)
        assert [h.state for h in heartbeats(rebooted, LEFT)] == [DriverState.BOOT, DriverState.IDLE]
        after = encoders(host.sync())
        assert host.emulator.drivers[LEFT].counters.boots == 2
    # Both wheels turn alike: the left count restarted at 0, the right one went on.
    right_turned = after[RIGHT].position_counts - before[RIGHT].position_counts
    assert right_turned > 100
    assert after[LEFT].position_counts == right_turned


def test_a_fault_condition_trips_and_keeps_the_driver_in_fault_until_it_is_gone() -> None:
    with lockstep_host() as host:  # the emulated supply is 24 V
        assert host.write(LEFT, "undervoltage_limit_v", 30.0).status is ParamStatus.OK
        [fault] = faults_of(host.last, LEFT)
        assert (fault.fault_code, fault.detail) == (FaultCode.UNDERVOLTAGE, 2400)
        assert [h.state for h in heartbeats(host.last, LEFT)] == [DriverState.FAULT]
        kept = host.command(LEFT, CommandCode.CLEAR_FAULTS)
        assert [f.fault_code for f in faults_of(kept, LEFT)] == [FaultCode.UNDERVOLTAGE]
        assert [h.state for h in heartbeats(kept, LEFT)] == [DriverState.FAULT]
        host.write_ok(LEFT, "undervoltage_limit_v", 10.0)
        cleared = host.command(LEFT, CommandCode.CLEAR_FAULTS)
        assert [h.state for h in heartbeats(cleared, LEFT)] == [DriverState.IDLE]


def test_a_second_fault_in_fault_sends_its_own_frame_and_keeps_the_first_code() -> None:
    with lockstep_host() as host:
        host.command(LEFT, CommandCode.EMERGENCY_STOP)
        host.write_ok(LEFT, "overtemperature_limit_c", 20.0)  # the drivers are at 30 degC
        [fault] = faults_of(host.last, LEFT)
        assert (fault.fault_code, fault.previous_state, fault.detail) == (
            FaultCode.OVERTEMPERATURE,
            DriverState.FAULT,
            30,
        )
        [heartbeat] = heartbeats(host.command(LEFT, CommandCode.DISABLE), LEFT)
        assert heartbeat.fault_code is FaultCode.EMERGENCY_STOP


def test_overcurrent_trips_when_the_torque_needs_more_than_the_current_limit() -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "torque_constant_nm_per_a", 0.01)  # 0.2 N.m is 20 A
        host.enable()
        received = host.cycles(3, (0.2, 0.2))
        driver = host.emulator.drivers[LEFT]
    assert (driver.state, driver.fault_code) == (DriverState.FAULT, FaultCode.OVERCURRENT)
    assert driver.applied_torque_nm == 0.0
    [fault] = faults_of(received, LEFT)
    assert fault.fault_code is FaultCode.OVERCURRENT
    # Checked at the end of each 1 ms substep: after the first, the lag is at 1 - 1/e of 20 A.
    assert fault.detail == round(0.2 * (1 - math.exp(-1)) / 0.01 * 100)  # in 10 mA units
    assert faults_of(received, RIGHT) == []

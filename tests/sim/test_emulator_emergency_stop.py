"""EMERGENCY_STOP in every state (PROTOCOL.md section 5): in FAULT it is one more fault, reported
once with a FAULT frame, and `fault_code` keeps the first; in BOOT it is latched."""

from __future__ import annotations

from firmware_protocol import (
    CommandCode,
    DriverState,
    Fault,
    FaultCode,
    Frame,
    Heartbeat,
    WheelSide,
    decode,
)
from sim_device.driver import DriverFirmware, DriverHardware
from sim_device.flash import FlashError, MemoryFlash, ParamValues
from tests.helpers.emulator_rig import LEFT, RIGHT, faults_of, heartbeats, lockstep_host

BOOT_NS = 50_000_000


def test_emergency_stop_in_fault_is_reported_once_and_fault_code_keeps_the_first() -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "overtemperature_limit_c", 20.0)  # the drivers are at 30 degC
        stopped = host.command(LEFT, CommandCode.EMERGENCY_STOP)
        again = host.command(LEFT, CommandCode.EMERGENCY_STOP)
        left = host.emulator.drivers[LEFT]
    [fault] = faults_of(stopped, LEFT)
    assert (fault.fault_code, fault.previous_state) == (FaultCode.EMERGENCY_STOP, DriverState.FAULT)
    [heartbeat] = heartbeats(stopped, LEFT)
    assert (heartbeat.state, heartbeat.fault_code) == (DriverState.FAULT, FaultCode.OVERTEMPERATURE)
    assert faults_of(again, LEFT) == []
    assert [h.fault_code for h in heartbeats(again, LEFT)] == [FaultCode.OVERTEMPERATURE]
    assert (left.state, left.fault_code) == (DriverState.FAULT, FaultCode.OVERTEMPERATURE)
    assert left.applied_torque_nm == 0.0


def test_emergency_stop_is_reported_again_after_the_faults_were_cleared() -> None:
    with lockstep_host() as host:
        host.command(RIGHT, CommandCode.EMERGENCY_STOP)
        [cleared] = heartbeats(host.command(RIGHT, CommandCode.CLEAR_FAULTS), RIGHT)
        [fault] = faults_of(host.command(RIGHT, CommandCode.EMERGENCY_STOP), RIGHT)
    assert cleared.state is DriverState.IDLE
    assert (fault.fault_code, fault.previous_state) == (FaultCode.EMERGENCY_STOP, DriverState.IDLE)


class _InvalidFlash(MemoryFlash):
    def load(self) -> ParamValues | None:
        raise FlashError("flash: not valid JSON")


def _driver_in_boot(
    flash: MemoryFlash, sent: list[Frame], supply_voltage_v: float = 24.0
) -> DriverFirmware:
    hardware = DriverHardware(
        WheelSide.LEFT, LEFT, supply_voltage_v=supply_voltage_v, boot_duration_ns=BOOT_NS
    )
    driver = DriverFirmware(hardware, flash, sent.append, lambda: 0)
    driver.boot(0, power_on=True)
    return driver


def _faults(sent: list[Frame]) -> list[tuple[FaultCode, DriverState]]:
    return [(m.fault_code, m.previous_state) for m in map(decode, sent) if isinstance(m, Fault)]


def test_emergency_stop_in_boot_is_latched_and_boot_ends_in_fault_emergency_stop() -> None:
    sent: list[Frame] = []
    driver = _driver_in_boot(MemoryFlash(), sent)
    driver.on_command(CommandCode.EMERGENCY_STOP, 1_000_000)
    assert (driver.state, _faults(sent)) == (DriverState.BOOT, [])
    driver.on_time(BOOT_NS)
    assert (driver.state, driver.fault_code) == (DriverState.FAULT, FaultCode.EMERGENCY_STOP)
    assert _faults(sent) == [(FaultCode.EMERGENCY_STOP, DriverState.BOOT)]


def test_a_boot_ending_in_emergency_stop_reports_invalid_parameters_too() -> None:
    sent: list[Frame] = []
    driver = _driver_in_boot(_InvalidFlash(), sent)
    driver.on_command(CommandCode.EMERGENCY_STOP, 1_000_000)
    driver.on_time(BOOT_NS)
    assert _faults(sent) == [
        (FaultCode.EMERGENCY_STOP, DriverState.BOOT),
        (FaultCode.PARAMETERS, DriverState.FAULT),
    ]
    last = [m for m in map(decode, sent) if isinstance(m, Heartbeat)][-1]
    assert (last.state, last.fault_code, last.params_unsaved) == (
        DriverState.FAULT,
        FaultCode.EMERGENCY_STOP,
        True,
    )


def test_a_boot_ending_in_fault_reports_a_fault_condition_present_too() -> None:
    sent: list[Frame] = []
    driver = _driver_in_boot(_InvalidFlash(), sent, 8.0)  # under the 10 V limit
    driver.on_time(BOOT_NS)
    assert _faults(sent) == [
        (FaultCode.PARAMETERS, DriverState.BOOT),
        (FaultCode.UNDERVOLTAGE, DriverState.FAULT),
    ]
    assert driver.fault_code is FaultCode.PARAMETERS

"""HEARTBEAT `params_unsaved` after a boot on an invalid flash: the defaults in RAM are not what
the flash holds, so they count as unsaved until SAVE_PARAMETERS succeeds (PROTOCOL.md section 8)."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from firmware_protocol import CommandCode, DriverState, FaultCode
from tests.helpers.emulator_rig import LEFT, RIGHT, config, heartbeats, lockstep_host


def _invalid_left_flash(flash_dir: Path) -> None:
    (flash_dir / "left-driver.json").write_bytes(b"{ not json")


def test_a_driver_booted_on_an_invalid_flash_reports_its_parameters_unsaved(
    tmp_path: Path,
) -> None:
    _invalid_left_flash(tmp_path)
    with lockstep_host(config(flash_dir=tmp_path)) as host:
        booted = heartbeats(host.last, LEFT)[-1]
        left, right = host.emulator.drivers[LEFT], host.emulator.drivers[RIGHT]
    assert (booted.state, booted.fault_code) == (DriverState.FAULT, FaultCode.PARAMETERS)
    assert booted.params_unsaved
    assert left.params_unsaved
    assert not right.params_unsaved  # no file: nothing saved, nothing to save


def test_saving_the_defaults_over_an_invalid_flash_clears_params_unsaved_and_the_fault(
    tmp_path: Path,
) -> None:
    _invalid_left_flash(tmp_path)
    with lockstep_host(config(flash_dir=tmp_path)) as host:
        [saved] = heartbeats(host.command(LEFT, CommandCode.SAVE_PARAMETERS), LEFT)
        assert not saved.params_unsaved
        rebooted = heartbeats(host.command(LEFT, CommandCode.REBOOT), LEFT)
    assert [h.state for h in rebooted] == [DriverState.BOOT, DriverState.IDLE]
    assert not rebooted[-1].params_unsaved


def test_clearing_the_fault_of_an_invalid_flash_leaves_params_unsaved(tmp_path: Path) -> None:
    _invalid_left_flash(tmp_path)
    with lockstep_host(config(flash_dir=tmp_path)) as host:
        [cleared] = heartbeats(host.command(LEFT, CommandCode.CLEAR_FAULTS), LEFT)
        rebooted = heartbeats(host.command(LEFT, CommandCode.REBOOT), LEFT)
    assert (cleared.state, cleared.params_unsaved) == (DriverState.IDLE, True)
    assert (rebooted[-1].state, rebooted[-1].params_unsaved) == (DriverState.FAULT, True)


def test_a_failed_save_over_an_invalid_flash_leaves_params_unsaved(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def disk_full(source: object, target: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    _invalid_left_flash(tmp_path)
    with lockstep_host(config(flash_dir=tmp_path)) as host:
        monkeypatch.setattr(os, "replace", disk_full)
        [after] = heartbeats(host.command(LEFT, CommandCode.SAVE_PARAMETERS), LEFT)
        monkeypatch.undo()
    assert (after.fault_code, after.params_unsaved) == (FaultCode.PARAMETERS, True)

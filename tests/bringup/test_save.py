"""save on the emulator: a driver that booted on invalid stored parameters is repaired by the
save it needs, and a save that fails is reported as failed."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from firmware_protocol import DriverState, FaultCode
from sim_device.emulator import RobotEmulator
from tests.helpers.bringup_bench import Bench, emulator_config, running_emulator

pytestmark = pytest.mark.wallclock

Rig = tuple[Bench, RobotEmulator]


def _rig(capsys: pytest.CaptureFixture[str], flash_dir: Path) -> Iterator[Rig]:
    rig = Bench(capsys, flash_dir)
    with running_emulator(rig.channel, emulator_config(flash_dir)) as emulator:
        yield rig, emulator


@pytest.fixture
def invalid_flash(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> Iterator[Rig]:
    """The left driver's flash holds something that is not a parameter file."""
    (tmp_path / "left-driver.json").write_text("not json\n")
    yield from _rig(capsys, tmp_path)


@pytest.fixture
def unwritable_flash(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> Iterator[Rig]:
    """The left driver's flash cannot be read nor written (a directory stands in its place)."""
    (tmp_path / "left-driver.json").mkdir()
    yield from _rig(capsys, tmp_path)


def test_save_repairs_a_driver_that_booted_on_invalid_parameters(invalid_flash: Rig) -> None:
    rig, emulator = invalid_flash
    driver = emulator.drivers[1]
    assert (driver.state, driver.fault_code) == (DriverState.FAULT, FaultCode.PARAMETERS)
    result = rig.run("save", "1")
    assert result.code == 0, result.err
    assert result.out.strip() == "node 1: parameters saved"
    stored = json.loads((rig.flash_dir / "left-driver.json").read_text())
    assert stored["parameters"]["node_id"] == 1


def test_a_save_that_fails_is_reported_as_failed(unwritable_flash: Rig) -> None:
    rig, emulator = unwritable_flash
    assert rig.run("clear-faults", "1").code == 0
    assert emulator.drivers[1].state is DriverState.IDLE
    result = rig.run("save", "1")
    assert result.code == 1
    assert result.err.strip() == (
        "afsmc-bringup: error: node 1: SAVE_PARAMETERS failed (FAULT PARAMETERS, detail 1)"
    )
    assert emulator.drivers[1].fault_code is FaultCode.PARAMETERS


def test_a_save_without_a_confirmation_is_a_timeout_naming_the_flag(unwritable_flash: Rig) -> None:
    rig, _ = unwritable_flash
    result = rig.run("save", "1", "--timeout", "0.3")
    assert result.code == 1
    assert "node 1 did not answer SAVE_PARAMETERS" in result.err
    assert "params_unsaved" in result.err

"""The parameter service of PROTOCOL.md section 8, and the flash that keeps it across restarts."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import pytest

from firmware_protocol import (
    PARAMETERS,
    PROTOCOL_VERSION,
    CommandCode,
    DriverState,
    FaultCode,
    Frame,
    ParamId,
    ParamOperation,
    ParamRequest,
    ParamResponse,
    ParamStatus,
    ValueType,
)
from firmware_protocol.params import float32
from sim_device.flash import FLASH_FORMAT
from tests.helpers.emulator_rig import (
    LEFT,
    RIGHT,
    config,
    faults_of,
    heartbeats,
    lockstep_host,
    one,
)


def test_every_parameter_reads_back_its_default_or_its_factory_setting() -> None:
    factory = {"node_id": RIGHT, "wheel_side": 1, "counts_per_rev": 4096}
    with lockstep_host() as host:
        for spec in PARAMETERS.values():
            response = host.read(RIGHT, spec.name)
            assert (response.status, response.param_id, response.value_type) == (
                ParamStatus.OK,
                spec.param_id,
                spec.value_type,
            )
            if spec.default is not None:
                assert response.value == spec.check(factory.get(spec.name, spec.default))
        version = host.read(RIGHT, "protocol_version").value
    assert version == PROTOCOL_VERSION.major << 8 | PROTOCOL_VERSION.minor


def test_uptime_is_virtual_time_since_boot_in_lockstep() -> None:
    with lockstep_host() as host:
        host.cycles(41)  # SYNC 40 is at 200 ms
        assert host.read(LEFT, "uptime_ms").value == 200


def test_a_write_takes_effect_at_once_and_marks_the_parameters_unsaved() -> None:
    with lockstep_host() as host:
        response = host.write(LEFT, "torque_limit_nm", 0.1)
        assert (response.status, response.value) == (ParamStatus.OK, float32(0.1))
        assert host.read(LEFT, "torque_limit_nm").value == float32(0.1)
        [heartbeat] = heartbeats(host.cycles(21), LEFT)
        assert heartbeat.params_unsaved
        assert host.emulator.drivers[LEFT].params["torque_limit_nm"] == float32(0.1)
        assert host.emulator.drivers[RIGHT].params["torque_limit_nm"] == 5.0


def _request(node_id: int, param_id: int, value_type: ValueType, value: float = 0) -> ParamRequest:
    operation = ParamOperation.READ if value_type is ValueType.NONE else ParamOperation.WRITE
    return ParamRequest(node_id, operation, param_id, value_type, value, tag=42)


@pytest.mark.parametrize(
    ("request_", "status"),
    [
        (_request(LEFT, 77, ValueType.NONE), ParamStatus.UNKNOWN_PARAMETER),
        (
            ParamRequest(LEFT, ParamOperation.READ, ParamId.NODE_ID, ValueType.UINT32, 1, 42),
            ParamStatus.INVALID_REQUEST,
        ),
        (_request(LEFT, ParamId.UPTIME_MS, ValueType.UINT32, 5), ParamStatus.READ_ONLY),
        (_request(LEFT, ParamId.TORQUE_LIMIT_NM, ValueType.INT32, 1), ParamStatus.TYPE_MISMATCH),
        (
            _request(LEFT, ParamId.WATCHDOG_TIMEOUT_MS, ValueType.UINT32, 1),
            ParamStatus.OUT_OF_RANGE,
        ),
        (_request(LEFT, ParamId.ENCODER_DIRECTION, ValueType.INT32, 0), ParamStatus.OUT_OF_RANGE),
    ],
)
def test_a_refused_request_says_why_and_leaves_the_value(
    request_: ParamRequest, status: ParamStatus
) -> None:
    with lockstep_host() as host:
        before = host.emulator.drivers[LEFT].params
        host.send(request_)
        response = one(ParamResponse, host.messages())
        after = host.emulator.drivers[LEFT]
    assert (response.status, response.tag) == (status, 42)
    assert after.params == before
    assert not after.params_unsaved


def test_writes_are_refused_while_enabled() -> None:
    with lockstep_host() as host:
        host.enable()
        response = host.write(LEFT, "torque_limit_nm", 0.1)
    assert (response.status, response.value) == (ParamStatus.WRONG_STATE, 5.0)


def test_saved_parameters_survive_a_restart_of_the_emulator(tmp_path: Path) -> None:
    with lockstep_host(config(flash_dir=tmp_path)) as host:
        host.write_ok(LEFT, "torque_limit_nm", 0.25)
        host.write_ok(LEFT, "watchdog_timeout_ms", 40)
        [saved] = heartbeats(host.command(LEFT, CommandCode.SAVE_PARAMETERS), LEFT)
        assert not saved.params_unsaved
        host.write_ok(LEFT, "heartbeat_period_ms", 50)  # written, never saved
    stored = json.loads((tmp_path / "left-driver.json").read_text(encoding="utf-8"))
    assert stored["format"] == FLASH_FORMAT
    assert stored["parameters"]["watchdog_timeout_ms"] == 40
    assert not (tmp_path / "right-driver.json").exists()
    with lockstep_host(config(flash_dir=tmp_path)) as host:
        assert host.read(LEFT, "torque_limit_nm").value == float32(0.25)
        assert host.read(LEFT, "watchdog_timeout_ms").value == 40
        assert host.read(LEFT, "heartbeat_period_ms").value == 100
        assert host.read(RIGHT, "torque_limit_nm").value == 5.0
        assert not host.emulator.drivers[LEFT].params_unsaved


def test_reboot_loses_unsaved_writes_and_keeps_saved_ones() -> None:
    with lockstep_host() as host:  # no flash directory: the flash lives as long as the emulator
        host.write_ok(LEFT, "torque_limit_nm", 0.25)
        host.command(LEFT, CommandCode.SAVE_PARAMETERS)
        host.write_ok(LEFT, "torque_limit_nm", 0.3)
        host.command(LEFT, CommandCode.REBOOT)
        assert host.read(LEFT, "torque_limit_nm").value == float32(0.25)


def test_a_new_node_id_takes_effect_after_save_and_reboot() -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "node_id", 5)
        assert host.read(LEFT, "node_id").value == 5  # held, not yet in use
        host.command(LEFT, CommandCode.SAVE_PARAMETERS)
        rebooted = host.command(LEFT, CommandCode.REBOOT)
        assert {h.node_id for h in heartbeats(rebooted)} == {5}
        assert host.read(5, "node_id").value == 5
        assert host.emulator.drivers[LEFT].node_id == 5  # still keyed by its first node id


def test_invalid_stored_parameters_boot_into_fault_with_the_defaults(tmp_path: Path) -> None:
    (tmp_path / "left-driver.json").write_text(
        json.dumps({"format": FLASH_FORMAT, "parameters": {"watchdog_timeout_ms": 0}}),
        encoding="utf-8",
    )
    (tmp_path / "right-driver.json").write_text("{ not json", encoding="utf-8")
    with lockstep_host(config(flash_dir=tmp_path)) as host:
        boot = host.last
        assert host.read(LEFT, "watchdog_timeout_ms").value == 25
    for node_id in (LEFT, RIGHT):
        [fault] = faults_of(boot, node_id)
        assert (fault.fault_code, fault.previous_state, fault.detail) == (
            FaultCode.PARAMETERS,
            DriverState.BOOT,
            0,
        )
        assert heartbeats(boot, node_id)[-1].state is DriverState.FAULT


def test_a_failed_save_raises_fault_parameters_and_says_which_file_and_why(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def disk_full(source: object, target: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    with lockstep_host(config(flash_dir=tmp_path)) as host:
        monkeypatch.setattr(os, "replace", disk_full)
        received = host.command(RIGHT, CommandCode.SAVE_PARAMETERS)
        monkeypatch.undo()
    [fault] = faults_of(received, RIGHT)
    assert (fault.fault_code, fault.detail) == (FaultCode.PARAMETERS, 1)
    # The fault code alone does not say why: the emulator's log does.
    [warning] = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert f"{tmp_path / 'right-driver.json'}: cannot save the parameters" in warning
    assert "No space left on device" in warning


def test_a_request_that_cannot_be_decoded_is_not_answered() -> None:
    with lockstep_host() as host:
        frame = _request(LEFT, ParamId.NODE_ID, ValueType.NONE).encode()
        host.send(Frame(frame.arbitration_id, frame.data[:2] + b"\x09" + frame.data[3:]))
        assert host.messages() == []
        assert host.emulator.counters.bad_value == 1

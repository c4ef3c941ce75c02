"""A flash file of any content boots its driver: with the stored parameters when they are valid,
with the defaults in FAULT PARAMETERS otherwise (PROTOCOL.md section 13); never an exception."""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Mapping
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_protocol import (
    PARAMETERS,
    CommandCode,
    DriverState,
    FaultCode,
    ParamId,
    ParamSpec,
    ValueType,
    WheelSide,
)
from sim_device.driver import DriverFirmware, DriverHardware, DriverStatus
from sim_device.flash import FLASH_FORMAT, FileFlash, FlashError
from tests.helpers.emulator_rig import LEFT, config, faults_of, heartbeats, lockstep_host

WRITABLE = [spec for spec in PARAMETERS.values() if not spec.read_only]
HARDWARE = DriverHardware(mounted_side=WheelSide.LEFT, factory_node_id=LEFT)


def _flash_file(parameters: object, **extra: object) -> bytes:
    document = {"format": FLASH_FORMAT, "parameters": parameters, **extra}
    return json.dumps(document).encode("utf-8")


def _booted(path: Path) -> DriverStatus:
    """A driver with its flash in `path`, booted at power-on."""
    driver = DriverFirmware(HARDWARE, FileFlash(path), lambda frame: None, lambda: 0)
    driver.boot(0, power_on=True)
    return driver.status(0)


@functools.cache
def _factory_params() -> Mapping[str, int | float]:
    return _booted(Path("/nonexistent/left-driver.json")).params


def _factory() -> dict[str, int | float]:
    """The parameters of a driver whose flash holds nothing: its factory settings."""
    return dict(_factory_params())


BAD_FILES = {
    "not UTF-8": b"\xff\xfe",
    "not UTF-8 inside a string": b'{"format": "\xff"}',
    "not JSON": b"{ not json",
    "empty": b"",
    "a BOM": b"\xef\xbb\xbf" + _flash_file({}),
    "nested too deeply": b"[" * 100_000,
    "an integer of more digits than Python reads": b"1" + b"0" * 5000,
    "a list": b"[]",
    "a string": b'"afsmc-sim driver flash 1"',
    "null": b"null",
    "no format": json.dumps({"parameters": {}}).encode(),
    "another format": json.dumps({"format": "afsmc-sim driver flash 2", "parameters": {}}).encode(),
    "a format that is not a string": json.dumps(
        {"format": [FLASH_FORMAT], "parameters": {}}
    ).encode(),
    "an unknown key": _flash_file({}, comment="hand-edited"),
    "no parameters": json.dumps({"format": FLASH_FORMAT}).encode(),
    "parameters as a list": _flash_file([["torque_limit_nm", 1.0]]),
    "parameters as a string": _flash_file("torque_limit_nm=1.0"),
    "an unknown parameter": _flash_file({"torque_limit": 1.0}),
    "a read-only parameter": _flash_file({"serial_number": 7}),
    "a float too large for a float": b'{"format": "afsmc-sim driver flash 1", '
    b'"parameters": {"torque_limit_nm": 1e400}}',
    "an integer too large for a float": b'{"format": "afsmc-sim driver flash 1", '
    b'"parameters": {"torque_limit_nm": 1' + b"0" * 400 + b"}}",
    "an integer too large for a float32": _flash_file({"torque_limit_nm": 10**39}),
    "an integer too large for a uint32": _flash_file({"watchdog_timeout_ms": 10**400}),
    "NaN": b'{"format": "afsmc-sim driver flash 1", "parameters": {"torque_limit_nm": NaN}}',
    "infinity": _flash_file({"current_limit_a": float("inf")}),
    "a number as a string": _flash_file({"torque_limit_nm": "1.0"}),
    "a bool for a float": _flash_file({"torque_limit_nm": True}),
    "a bool for an integer": _flash_file({"wheel_side": False}),
    "a float for an integer": _flash_file({"watchdog_timeout_ms": 25.0}),
    "a nested object": _flash_file({"torque_limit_nm": {"value": 1.0}}),
    "a list for a number": _flash_file({"torque_limit_nm": [1.0]}),
    "null for a number": _flash_file({"torque_limit_nm": None}),
    "out of range": _flash_file({"watchdog_timeout_ms": 0}),
    "not one of the choices": _flash_file({"can_bitrate_kbit_s": 300}),
}


@pytest.mark.parametrize("content", BAD_FILES.values(), ids=BAD_FILES.keys())
def test_an_invalid_flash_file_is_a_flash_error(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "left-driver.json"
    path.write_bytes(content)
    with pytest.raises(FlashError) as raised:
        FileFlash(path).load()
    assert str(path) in str(raised.value)


@pytest.mark.parametrize("content", BAD_FILES.values(), ids=BAD_FILES.keys())
def test_an_invalid_flash_file_boots_into_fault_parameters_with_the_defaults(
    tmp_path: Path, content: bytes
) -> None:
    (tmp_path / "left-driver.json").write_bytes(content)
    with lockstep_host(config(flash_dir=tmp_path)) as host:
        boot = host.last
        left = host.emulator.drivers[LEFT]
    [fault] = faults_of(boot, LEFT)
    assert (fault.fault_code, fault.previous_state, fault.detail) == (
        FaultCode.PARAMETERS,
        DriverState.BOOT,
        0,
    )
    assert (left.state, left.fault_code) == (DriverState.FAULT, FaultCode.PARAMETERS)
    assert left.params == _factory()


def test_a_reboot_onto_a_flash_file_gone_bad_ends_in_fault_parameters(tmp_path: Path) -> None:
    with lockstep_host(config(flash_dir=tmp_path)) as host:
        host.write_ok(LEFT, "torque_limit_nm", 0.25)
        host.command(LEFT, CommandCode.SAVE_PARAMETERS)
        (tmp_path / "left-driver.json").write_bytes(b"\xff\xfe")
        rebooted = host.command(LEFT, CommandCode.REBOOT)
        left = host.emulator.drivers[LEFT]
        assert host.emulator.counters.internal_errors == 0
    assert [h.state for h in heartbeats(rebooted, LEFT)] == [DriverState.BOOT, DriverState.FAULT]
    assert (left.state, left.fault_code) == (DriverState.FAULT, FaultCode.PARAMETERS)
    assert left.params["torque_limit_nm"] == 5.0


def test_a_flash_file_of_some_parameters_keeps_the_defaults_of_the_others(tmp_path: Path) -> None:
    path = tmp_path / "left-driver.json"
    path.write_bytes(_flash_file({"watchdog_timeout_ms": 40, "torque_limit_nm": 0.5}))
    status = _booted(path)
    assert (status.state, status.fault_code) == (DriverState.IDLE, FaultCode.NONE)
    assert status.params == {**_factory(), "watchdog_timeout_ms": 40, "torque_limit_nm": 0.5}


def test_two_emulators_saving_to_one_flash_file_at_once_both_succeed_and_leave_a_whole_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "left-driver.json"
    first, second = FileFlash(path), FileFlash(path)
    rename = os.replace
    others = [lambda: second.save({ParamId.TORQUE_LIMIT_NM: 0.5})]

    def rename_after_the_other_save(source: str | os.PathLike[str], target: Path) -> None:
        # The other emulator's whole save falls between this one's write and its rename.
        while others:
            others.pop()()
        rename(source, target)

    monkeypatch.setattr(os, "replace", rename_after_the_other_save)
    first.save({ParamId.TORQUE_LIMIT_NM: 0.25})
    monkeypatch.undo()
    assert FileFlash(path).load() == {ParamId.TORQUE_LIMIT_NM: 0.25}
    assert [p.name for p in tmp_path.iterdir()] == ["left-driver.json"]


def test_a_save_is_on_disk_before_it_replaces_the_flash_and_the_rename_before_it_returns(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # After a power loss a renamed file whose data never reached the disk can be empty: the
    # driver would boot in FAULT PARAMETERS with both the old and the new parameters lost.
    path = tmp_path / "left-driver.json"
    events: list[tuple[str, str]] = []
    fsync, rename = os.fsync, os.replace

    def synced(descriptor: int) -> None:
        events.append(("fsync", os.readlink(f"/proc/self/fd/{descriptor}")))
        fsync(descriptor)

    def renamed(source: str | os.PathLike[str], target: Path) -> None:
        events.append(("rename", os.fspath(source)))
        rename(source, target)

    monkeypatch.setattr(os, "fsync", synced)
    monkeypatch.setattr(os, "replace", renamed)
    FileFlash(path).save({ParamId.TORQUE_LIMIT_NM: 0.25})
    monkeypatch.undo()
    (_, partial), *_ = (e for e in events if e[0] == "rename")
    assert partial.endswith(".partial")
    assert events == [("fsync", partial), ("rename", partial), ("fsync", str(tmp_path))]
    assert FileFlash(path).load() == {ParamId.TORQUE_LIMIT_NM: 0.25}


# --------------------------------------------------------------------------- property tests

_SPECS = {spec.name: spec for spec in WRITABLE}
_json_scalars = (
    st.none()
    | st.booleans()
    | st.integers()
    | st.integers(min_value=2**64, max_value=10**400)
    | st.floats()
    | st.text(max_size=8)
)
_json = st.recursive(
    _json_scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


def _in_range(spec: ParamSpec) -> st.SearchStrategy[int | float]:
    if spec.choices is not None:
        return st.sampled_from(spec.choices)
    if spec.value_type is ValueType.FLOAT32:
        return st.floats(float(spec.minimum), float(spec.maximum))
    return st.integers(int(spec.minimum), int(spec.maximum))


@st.composite
def _parameter_tables(draw: st.DrawFn) -> dict[str, object]:
    """Mostly writable parameters with values in range, sometimes anything else."""
    names = draw(st.lists(st.sampled_from(sorted(_SPECS)), max_size=5, unique=True))
    if draw(st.integers(0, 4)) == 0:
        names.append(draw(st.text(max_size=8)))
    table: dict[str, object] = {}
    for name in names:
        spec = _SPECS.get(name)
        if spec is not None and draw(st.integers(0, 9)) > 0:
            table[name] = draw(_in_range(spec))
        else:
            table[name] = draw(_json)
    return table


_documents = st.one_of(
    st.fixed_dictionaries({"format": st.just(FLASH_FORMAT), "parameters": _parameter_tables()}),
    st.fixed_dictionaries(
        {"format": st.just(FLASH_FORMAT) | _json, "parameters": _parameter_tables() | _json},
        optional={"other": _json},
    ),
    _json,
)


def _expected(document: object) -> dict[str, int | float] | None:
    """The parameters a driver booted on `document` holds; None when it must be invalid."""
    if not isinstance(document, dict) or set(document) != {"format", "parameters"}:
        return None
    table = document["parameters"]
    if document["format"] != FLASH_FORMAT or not isinstance(table, dict):
        return None
    held = _factory()
    for name, value in table.items():
        spec = _SPECS.get(name)
        if spec is None or not spec.accepts(value):
            return None
        held[name] = spec.check(value)
    return held


def _assert_booted_as_expected(status: DriverStatus, expected: Mapping[str, object] | None) -> None:
    assert status.state is not DriverState.BOOT
    if expected is None:
        assert (status.state, status.fault_code) == (DriverState.FAULT, FaultCode.PARAMETERS)
        assert status.params == _factory()
    else:
        assert status.fault_code is not FaultCode.PARAMETERS
        assert status.params == expected


@given(document=_documents)
@settings(max_examples=400, deadline=None)
def test_any_json_in_the_flash_boots_with_its_parameters_or_in_fault_parameters(
    tmp_path_factory: pytest.TempPathFactory, document: object
) -> None:
    path = tmp_path_factory.getbasetemp() / "json-driver.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    _assert_booted_as_expected(_booted(path), _expected(document))


@given(content=st.binary(max_size=64) | _documents.map(lambda d: json.dumps(d).encode()))
@settings(max_examples=400, deadline=None)
def test_any_bytes_in_the_flash_boot_with_their_parameters_or_in_fault_parameters(
    tmp_path_factory: pytest.TempPathFactory, content: bytes
) -> None:
    path = tmp_path_factory.getbasetemp() / "bytes-driver.json"
    path.write_bytes(content)
    try:
        document = json.loads(content.decode("utf-8"))
    except (ValueError, RecursionError):
        expected = None
    else:
        expected = _expected(document)
    _assert_booted_as_expected(_booted(path), expected)

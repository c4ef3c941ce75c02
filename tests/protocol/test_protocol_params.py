"""The parameter table is complete and consistent, and its rules are those drivers apply."""

from __future__ import annotations

import pytest

from firmware_protocol import (
    PARAMETERS,
    DriverState,
    ParameterError,
    ParamId,
    ParamOperation,
    ParamRequest,
    ParamStatus,
    RangeError,
    ValueType,
    decode,
    parameter,
    read_request,
    write_request,
)
from firmware_protocol.params import (
    defaults,
    evaluate_request,
    float32,
    pack_firmware_version,
    response,
    unpack_firmware_version,
)


def test_every_parameter_id_has_exactly_one_spec() -> None:
    assert list(PARAMETERS) == sorted(ParamId)
    for param_id, spec in PARAMETERS.items():
        assert spec.param_id is param_id
        assert spec.name == param_id.name.lower()
        assert spec.value_type is not ValueType.NONE
        assert spec.description


def test_every_default_is_in_range_and_read_only_ones_have_none() -> None:
    for spec in PARAMETERS.values():
        if spec.read_only:
            assert spec.default is None
        else:
            assert spec.default is not None
            held = float32(spec.default) if spec.value_type is ValueType.FLOAT32 else spec.default
            assert spec.check(spec.default) == held
            assert spec.accepts(spec.minimum) and spec.accepts(spec.maximum)


def test_the_documented_defaults_hold() -> None:
    assert defaults()[ParamId.WATCHDOG_TIMEOUT_MS] == 25
    assert defaults()[ParamId.HEARTBEAT_PERIOD_MS] == 100
    assert defaults()[ParamId.NODE_ID] == 1
    assert parameter("firmware_version").read_only


def test_parameters_are_found_by_id_or_name_and_unknown_ones_are_refused() -> None:
    assert parameter(6) is parameter("TORQUE_LIMIT_NM") is PARAMETERS[ParamId.TORQUE_LIMIT_NM]
    with pytest.raises(ParameterError, match="200"):
        parameter(200)
    with pytest.raises(ParameterError, match="speed_limit"):
        parameter("speed_limit")


def test_write_request_is_checked_against_the_table_before_sending() -> None:
    request = write_request(2, "torque_limit_nm", 0.1, tag=4)
    assert request == ParamRequest(
        2, ParamOperation.WRITE, ParamId.TORQUE_LIMIT_NM, ValueType.FLOAT32, float32(0.1), 4
    )
    assert decode(request.encode()) == request
    with pytest.raises(RangeError, match=r"torque_limit_nm: 40\.0 is outside"):
        write_request(2, "torque_limit_nm", 40.0)
    with pytest.raises(RangeError, match="is not one of"):
        write_request(2, "encoder_direction", 0)
    with pytest.raises(RangeError, match="is not one of"):
        write_request(2, "can_bitrate_kbit_s", 300)
    with pytest.raises(RangeError, match="not an integer"):
        write_request(2, "watchdog_timeout_ms", 25.0)
    with pytest.raises(ParameterError, match="read-only"):
        write_request(2, "serial_number", 5)


def test_read_request_asks_for_no_value() -> None:
    request = read_request(1, ParamId.COUNTS_PER_REV, tag=9)
    assert request.value_type is ValueType.NONE and request.value == 0
    assert decode(request.encode()) == request


@pytest.mark.parametrize(
    ("request_", "state", "status"),
    [
        (read_request(1, "node_id"), DriverState.ENABLED, ParamStatus.OK),
        (ParamRequest(1, ParamOperation.READ, 99), DriverState.IDLE, ParamStatus.UNKNOWN_PARAMETER),
        (
            ParamRequest(1, ParamOperation.READ, 1, ValueType.UINT32, 1),
            DriverState.IDLE,
            ParamStatus.INVALID_REQUEST,
        ),
        (
            ParamRequest(1, ParamOperation.WRITE, ParamId.UPTIME_MS, ValueType.UINT32, 1),
            DriverState.IDLE,
            ParamStatus.READ_ONLY,
        ),
        (write_request(1, "watchdog_timeout_ms", 50), DriverState.ENABLED, ParamStatus.WRONG_STATE),
        (write_request(1, "watchdog_timeout_ms", 50), DriverState.FAULT, ParamStatus.OK),
        (
            ParamRequest(1, ParamOperation.WRITE, ParamId.WATCHDOG_TIMEOUT_MS, ValueType.INT32, 50),
            DriverState.IDLE,
            ParamStatus.TYPE_MISMATCH,
        ),
        (
            ParamRequest(1, ParamOperation.WRITE, ParamId.WATCHDOG_TIMEOUT_MS, ValueType.UINT32, 1),
            DriverState.IDLE,
            ParamStatus.OUT_OF_RANGE,
        ),
    ],
)
def test_a_driver_answers_each_request_with_the_documented_status(
    request_: ParamRequest, state: DriverState, status: ParamStatus
) -> None:
    assert evaluate_request(request_, state) is status


def test_response_carries_the_parameter_type_and_the_request_tag() -> None:
    request = read_request(2, "counts_per_rev", tag=77)
    answer = response(request, ParamStatus.OK, 4096)
    assert (answer.node_id, answer.value_type, answer.value, answer.tag) == (
        2,
        ValueType.UINT32,
        4096,
        77,
    )
    unknown = response(ParamRequest(2, ParamOperation.READ, 99), ParamStatus.UNKNOWN_PARAMETER, 0)
    assert unknown.value_type is ValueType.NONE
    assert decode(unknown.encode()) == unknown


def test_firmware_version_packs_three_bytes() -> None:
    assert pack_firmware_version(1, 2, 3) == 0x010203
    assert unpack_firmware_version(0x010203) == (1, 2, 3)
    with pytest.raises(RangeError):
        pack_firmware_version(256, 0, 0)

"""The emulator answers a PARAM_REQUEST carrying a FLOAT32 NaN or infinity (PROTOCOL.md
section 8): a WRITE is OUT_OF_RANGE and leaves the value, a READ is INVALID_REQUEST."""

from __future__ import annotations

import math
import struct

import pytest

from firmware_protocol import Frame, ParamId, ParamResponse, ParamStatus, ValueType
from firmware_protocol.ids import PARAM_REQUEST_BASE
from tests.helpers.emulator_rig import LEFT, lockstep_host, one

READ, WRITE = 1, 2
NON_FINITE = [math.nan, math.inf, -math.inf]


def _request(operation: int, param_id: int, value: float) -> Frame:
    head = bytes([operation, param_id, int(ValueType.FLOAT32), 7])
    return Frame(PARAM_REQUEST_BASE + LEFT, head + struct.pack("<f", value))


@pytest.mark.parametrize("value", NON_FINITE)
def test_a_write_of_a_non_finite_float32_is_answered_out_of_range(value: float) -> None:
    with lockstep_host() as host:
        host.send(_request(WRITE, ParamId.TORQUE_LIMIT_NM, value))
        response = one(ParamResponse, host.messages(), LEFT)
        left = host.emulator.drivers[LEFT]
        counters = host.emulator.counters
    assert (response.status, response.param_id, response.tag) == (
        ParamStatus.OUT_OF_RANGE,
        ParamId.TORQUE_LIMIT_NM,
        7,
    )
    assert (response.value_type, response.value) == (ValueType.FLOAT32, 5.0)
    assert left.params["torque_limit_nm"] == 5.0
    assert not left.params_unsaved
    assert (counters.bad_value, left.counters.param_requests) == (0, 1)


@pytest.mark.parametrize("value", NON_FINITE)
def test_a_read_carrying_a_non_finite_float32_is_answered_invalid_request(value: float) -> None:
    with lockstep_host() as host:
        host.send(_request(READ, ParamId.TORQUE_LIMIT_NM, value))
        response = one(ParamResponse, host.messages(), LEFT)
    assert (response.status, response.value, response.tag) == (
        ParamStatus.INVALID_REQUEST,
        5.0,
        7,
    )


def test_a_write_of_a_finite_float32_too_large_is_answered_out_of_range_too() -> None:
    with lockstep_host() as host:
        host.send(_request(WRITE, ParamId.TORQUE_LIMIT_NM, 1e30))
        response = one(ParamResponse, host.messages(), LEFT)
    assert (response.status, response.value) == (ParamStatus.OUT_OF_RANGE, 5.0)

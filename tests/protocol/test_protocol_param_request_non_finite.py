"""A PARAM_REQUEST carrying a FLOAT32 NaN or infinity decodes as sent and is refused by the rules
of PROTOCOL.md section 8; a PARAM_RESPONSE carrying one does not decode."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_protocol import (
    DriverState,
    Frame,
    ParamId,
    ParamOperation,
    ParamRequest,
    ParamResponse,
    ParamStatus,
    RangeError,
    ValueType,
    decode,
)
from firmware_protocol.ids import PARAM_REQUEST_BASE, PARAM_RESPONSE_BASE
from firmware_protocol.params import evaluate_request

NON_FINITE = {
    "NaN": struct.pack("<f", math.nan),
    "a NaN with payload": struct.pack("<I", 0x7FA00001),
    "a negative NaN": struct.pack("<I", 0xFFC00000),
    "infinity": struct.pack("<f", math.inf),
    "minus infinity": struct.pack("<f", -math.inf),
}
_FLOAT32 = int(ValueType.FLOAT32)


def _request_frame(operation: int, param_id: int, value_type: int, value: bytes) -> Frame:
    return Frame(PARAM_REQUEST_BASE + 1, bytes([operation, param_id, value_type, 7]) + value)


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("value", NON_FINITE.values(), ids=NON_FINITE.keys())
def test_a_request_of_a_non_finite_float32_decodes_as_sent(value: bytes) -> None:
    frame = _request_frame(2, ParamId.TORQUE_LIMIT_NM, _FLOAT32, value)
    request = decode(frame)
    assert isinstance(request, ParamRequest)
    assert (request.operation, request.param_id, request.value_type, request.tag) == (
        ParamOperation.WRITE,
        ParamId.TORQUE_LIMIT_NM,
        ValueType.FLOAT32,
        7,
    )
    assert isinstance(request.value, float)
    assert _same(request.value, struct.unpack("<f", value)[0])
    with pytest.raises(RangeError):  # a host never sends one
        request.encode()


@given(bits=st.integers(0, 2**32 - 1), operation=st.sampled_from(ParamOperation))
def test_a_float32_request_decodes_whatever_its_value_bits(
    bits: int, operation: ParamOperation
) -> None:
    frame = _request_frame(
        int(operation), ParamId.TORQUE_LIMIT_NM, _FLOAT32, struct.pack("<I", bits)
    )
    request = ParamRequest.decode(frame)
    assert _same(request.value, struct.unpack("<f", struct.pack("<I", bits))[0])


@pytest.mark.parametrize("value", NON_FINITE.values(), ids=NON_FINITE.keys())
@pytest.mark.parametrize(
    ("operation", "param_id", "state", "status"),
    [
        (ParamOperation.WRITE, ParamId.TORQUE_LIMIT_NM, DriverState.IDLE, ParamStatus.OUT_OF_RANGE),
        (
            ParamOperation.WRITE,
            ParamId.CURRENT_LIMIT_A,
            DriverState.FAULT,
            ParamStatus.OUT_OF_RANGE,
        ),
        (
            ParamOperation.WRITE,
            ParamId.TORQUE_LIMIT_NM,
            DriverState.ENABLED,
            ParamStatus.WRONG_STATE,
        ),
        (
            ParamOperation.WRITE,
            ParamId.WATCHDOG_TIMEOUT_MS,
            DriverState.IDLE,
            ParamStatus.TYPE_MISMATCH,
        ),
        (ParamOperation.WRITE, ParamId.UPTIME_MS, DriverState.IDLE, ParamStatus.READ_ONLY),
        (ParamOperation.WRITE, 77, DriverState.IDLE, ParamStatus.UNKNOWN_PARAMETER),
        (
            ParamOperation.READ,
            ParamId.TORQUE_LIMIT_NM,
            DriverState.IDLE,
            ParamStatus.INVALID_REQUEST,
        ),
        (ParamOperation.READ, 77, DriverState.IDLE, ParamStatus.UNKNOWN_PARAMETER),
    ],
)
def test_a_request_of_a_non_finite_float32_gets_the_status_section_8_gives(
    value: bytes, operation: ParamOperation, param_id: int, state: DriverState, status: ParamStatus
) -> None:
    request = ParamRequest.decode(_request_frame(int(operation), param_id, _FLOAT32, value))
    assert evaluate_request(request, state) is status


@pytest.mark.parametrize("value", NON_FINITE.values(), ids=NON_FINITE.keys())
def test_a_response_of_a_non_finite_float32_does_not_decode(value: bytes) -> None:
    data = bytes([int(ParamStatus.OK), ParamId.TORQUE_LIMIT_NM, _FLOAT32, 7]) + value
    with pytest.raises(RangeError) as raised:
        ParamResponse.decode(Frame(PARAM_RESPONSE_BASE + 1, data))
    assert raised.value.signal == "value_float32"

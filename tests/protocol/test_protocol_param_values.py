"""A parameter value of any size or kind is either held or refused with a RangeError."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_protocol import PARAMETERS, ParamId, ParamSpec, RangeError, ValueType, write_request
from firmware_protocol.params import float32

FLOAT32_PARAMETERS = [spec for spec in PARAMETERS.values() if spec.value_type is ValueType.FLOAT32]


@pytest.mark.parametrize("value", [10**39, 10**309, 10**400, -(10**400)])
@pytest.mark.parametrize("spec", FLOAT32_PARAMETERS, ids=lambda spec: spec.name)
def test_an_integer_too_large_for_a_float32_is_out_of_range(spec: ParamSpec, value: int) -> None:
    with pytest.raises(RangeError) as raised:
        spec.check(value)
    assert (raised.value.signal, raised.value.maximum) == (spec.name, spec.maximum)


def test_a_write_request_of_an_integer_too_large_for_a_float_is_refused() -> None:
    with pytest.raises(RangeError):
        write_request(1, "torque_limit_nm", 10**400)


def test_a_float32_parameter_holds_an_integer_in_range_as_a_float() -> None:
    held = PARAMETERS[ParamId.TORQUE_LIMIT_NM].check(1)
    assert (held, type(held)) == (1.0, float)


@given(
    value=st.integers()
    | st.integers(min_value=2**1023, max_value=10**1000)
    | st.floats()
    | st.booleans()
    | st.none()
    | st.text(max_size=4)
)
def test_every_check_holds_a_value_in_range_or_raises_a_range_error(value: object) -> None:
    for spec in PARAMETERS.values():
        try:
            held = spec.check(value)
        except RangeError:
            continue
        if spec.value_type is ValueType.FLOAT32:
            assert type(held) is float
            assert float32(spec.minimum) <= held <= float32(spec.maximum)
        else:
            assert type(held) is int
            assert spec.minimum <= held <= spec.maximum

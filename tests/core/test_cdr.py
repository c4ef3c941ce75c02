"""Fixed-size ROS 2 messages: the writer's bytes decode with the mcap project's own ROS 2 CDR
decoder (what Foxglove and ROS 2 tools read), and the schema text reads back to the same layout."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from afsmc_hil.runlog.cdr import (
    ENCAPSULATION_CDR_LE,
    TIME_TYPE,
    Field,
    FixedMessage,
    MessageDefinitionError,
    parse_ros2msg,
)
from tests.helpers.mcap_messages import plain

# Every alignment case: 1-byte fields before 8-, 4- and 2-byte ones, an array, a Time late on.
MIXED = FixedMessage(
    "test_msgs/msg/Mixed",
    [
        Field("flag", "bool"),
        Field("value", "float64", "after 7 bytes of padding"),
        Field("small", "uint8"),
        Field("count", "uint32"),
        Field("level", "int16"),
        Field("stamp", TIME_TYPE),
        Field("payload", "uint8[3]"),
        Field("big", "int64"),
        Field("ratio", "float32"),
    ],
)
VALUES: tuple[Any, ...] = (True, -1.25e-7, 200, 4_000_000_000, -300, 12, 999_999_999, 1, 2, 3)
VALUES += (-(2**62), 0.5)


def _ros2_decode(message: FixedMessage, data: bytes) -> dict[str, Any]:
    schema = Schema(
        id=1, name=message.name, encoding="ros2msg", data=message.schema_text().encode()
    )
    decoder = DecoderFactory().decoder_for("cdr", schema)
    assert decoder is not None
    decoded: dict[str, Any] = plain(decoder(data))
    return decoded


def test_packed_messages_decode_with_the_ros2_decoder() -> None:
    data = MIXED.pack(*VALUES)
    assert data.startswith(ENCAPSULATION_CDR_LE)
    assert len(data) == MIXED.size
    decoded = _ros2_decode(MIXED, data)
    assert decoded == {
        "flag": True,
        "value": -1.25e-7,
        "small": 200,
        "count": 4_000_000_000,
        "level": -300,
        "stamp": {"sec": 12, "nanosec": 999_999_999},
        "payload": b"\x01\x02\x03",
        "big": -(2**62),
        "ratio": 0.5,
    }


def test_the_numpy_layout_reads_the_packed_bytes() -> None:
    rows = np.frombuffer(MIXED.pack(*VALUES) * 3, dtype=MIXED.dtype)
    assert rows.size == 3
    assert rows["value"].tolist() == [-1.25e-7] * 3
    assert rows["stamp.nanosec"].tolist() == [999_999_999] * 3
    assert rows["payload"][1].tolist() == [1, 2, 3]
    assert MIXED.decode(MIXED.pack(*VALUES))["big"] == -(2**62)


def test_non_finite_numbers_are_kept() -> None:
    message = FixedMessage("t/msg/F", [Field("a", "float64"), Field("b", "float64")])
    decoded = _ros2_decode(message, message.pack(math.nan, -math.inf))
    assert math.isnan(decoded["a"]) and decoded["b"] == -math.inf


def test_schema_text_reads_back_to_the_same_layout() -> None:
    again = parse_ros2msg(MIXED.name, MIXED.schema_text())
    assert again.dtype == MIXED.dtype
    assert again.columns == MIXED.columns
    assert again.schema_text() == MIXED.schema_text()


@pytest.mark.parametrize(
    ("field", "words"),
    [
        (Field("Upper", "float64"), "'Upper' is not a ROS 2 field name"),
        (Field("double__underscore", "float64"), "is not a ROS 2 field name"),
        (Field("name", "string"), "has type 'string'"),
        (Field("seq", "float64[]"), re.escape("has type 'float64[]'")),
    ],
)
def test_definitions_it_cannot_lay_out_are_refused_by_name(field: Field, words: str) -> None:
    with pytest.raises(MessageDefinitionError, match=words):
        FixedMessage("t/msg/Bad", [Field("ok", "uint8"), field])


def test_foreign_schema_text_is_refused_with_the_line() -> None:
    with pytest.raises(MessageDefinitionError, match="int32 LIMIT=5"):
        parse_ros2msg("t/msg/C", "int32 LIMIT=5\nfloat64 x\n")

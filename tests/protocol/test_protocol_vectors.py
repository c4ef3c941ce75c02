"""The golden vectors are current, and the codec and cantools reproduce every one of them."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from firmware_protocol import Frame, decode, decode_serial, encode_serial, message_name
from firmware_protocol.files import VECTORS_DIR
from firmware_protocol.ids import FIXED_IDS, NODE_BASES
from firmware_protocol.make_vectors import BUILDERS, build_vectors, render


def test_vector_files_are_what_make_vectors_writes() -> None:
    built = build_vectors()
    assert sorted(path.stem for path in VECTORS_DIR.glob("*.json")) == sorted(BUILDERS)
    for name, vectors in built.items():
        text = (VECTORS_DIR / f"{name}.json").read_text(encoding="utf-8")
        assert text == render(vectors), f"{name}.json is stale: run make_vectors"


def test_every_vector_has_the_documented_keys(vectors: list[dict[str, Any]]) -> None:
    for vector in vectors:
        assert set(vector) == {"message", "signals", "id", "data", "serial"}


def test_python_codec_reproduces_every_vector(vectors: list[dict[str, Any]]) -> None:
    for vector in vectors:
        frame = Frame(vector["id"], bytes.fromhex(vector["data"]))
        message = decode(frame)
        assert message_name(message) == vector["message"]
        signals = message.signals()
        if "crc" in vector["signals"]:
            signals = {"crc": frame.data[0], **signals}
        assert signals == vector["signals"], vector
        assert message.encode() == frame, vector
        assert encode_serial(frame).hex() == vector["serial"]
        assert decode_serial(bytes.fromhex(vector["serial"])[:-1]) == frame


def test_cantools_reproduces_every_vector(
    vectors: list[dict[str, Any]], dbc_message: Callable[[str], Any]
) -> None:
    for vector in vectors:
        message = dbc_message(vector["message"])
        data = bytes.fromhex(vector["data"])
        assert message.decode(data, decode_choices=False) == vector["signals"], vector
        assert message.encode(vector["signals"], strict=True) == data, vector


def test_vectors_cover_every_message_and_node_id_range(vectors: list[dict[str, Any]]) -> None:
    ids = {vector["id"] for vector in vectors}
    assert set(FIXED_IDS.values()) <= ids
    for base in NODE_BASES.values():
        assert {base + 1, base + 2, base + 31} <= ids


@pytest.mark.parametrize("message", ["TORQUE", "ENCODER"])
def test_vectors_walk_every_e2e_counter(vectors: list[dict[str, Any]], message: str) -> None:
    counters = {v["signals"]["counter"] for v in vectors if v["message"] == message}
    assert counters == set(range(16))


def test_vectors_reach_both_ends_of_every_integer_signal(
    vectors: list[dict[str, Any]], dbc: Any
) -> None:
    for dbc_msg in dbc.messages:
        name = dbc_msg.name.rsplit("_", 1)[0] if dbc_msg.name[-2:] in ("_1", "_2") else dbc_msg.name
        seen: dict[str, set[float]] = {}
        for vector in vectors:
            if vector["message"] == name:
                for signal, value in vector["signals"].items():
                    seen.setdefault(signal, set()).add(value)
        for signal in dbc_msg.signals:
            if signal.is_float or signal.name == "crc":
                continue
            # In raw steps: the DBC writes 20.97151 for the 2097151 * 1e-5 a decoder computes.
            raws = {round(value / signal.scale) for value in seen.get(signal.name, set())}
            assert round(signal.minimum / signal.scale) in raws, f"{name}.{signal.name} minimum"
            assert round(signal.maximum / signal.scale) in raws, f"{name}.{signal.name} maximum"

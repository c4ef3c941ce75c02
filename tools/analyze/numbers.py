"""The numbers of flat JSON messages with a fixed key order, read column by column.

Pure computation, no I/O. The run log's messages are written by one `json.dumps` call per
message with keys in a fixed order, so the n-th number of every message on a channel is the
same field. Instead of building a dict per message, the value spans are found with numpy (after
each `:` up to the next `,` or `}`), and only the wanted columns are converted, by numpy's
string-to-float cast: exactly the value Python's `float` reads, without a Python call per
number. `null` (a non-finite value) reads as NaN, `true`/`false` as 1/0.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

_COLON, _COMMA, _BRACE_OPEN, _BRACE_CLOSE, _QUOTE = 58, 44, 123, 125, 34


def leaf_names(message: bytes) -> tuple[list[str], list[str]]:
    """The dotted names of one message's number leaves and of its string leaves, in order."""
    numbers: list[str] = []
    strings: list[str] = []

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for key, item in value.items():
                walk(f"{prefix}{key}" if not prefix else f"{prefix}.{key}", item)
        elif isinstance(value, str):
            strings.append(prefix)
        else:
            numbers.append(prefix)

    walk("", json.loads(message))
    return numbers, strings


def normalise_literals(raw: bytes) -> bytes:
    """`null`, `true`, `false` replaced in place (same length) by text numpy reads."""
    return raw.replace(b"null", b"nan ").replace(b"true", b"1   ").replace(b"false", b"0    ")


def value_spans(buf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start and end of every number value in `buf`, and the start of every string value."""
    colons = np.flatnonzero(buf == _COLON)
    after = buf[colons + 1]
    is_string = after == _QUOTE
    is_number = ~is_string & (after != _BRACE_OPEN)
    starts = colons[is_number] + 1
    delimiters = np.flatnonzero((buf == _COMMA) | (buf == _BRACE_CLOSE))
    ends = delimiters[np.searchsorted(delimiters, starts)]
    return starts, ends, colons[is_string] + 2


def to_float(buf: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """The numbers written at `buf[starts[i]:ends[i]]`, parsed exactly."""
    if starts.size == 0:
        return np.zeros(0)
    widths = ends - starts
    width = int(widths.max())
    padded = np.concatenate([buf, np.zeros(width, dtype=np.uint8)])
    cols = np.arange(width)
    chars = padded[starts[:, None] + cols]
    chars[cols >= widths[:, None]] = 0
    return np.ascontiguousarray(chars).view(f"S{width}").reshape(-1).astype(np.float64)


def columns(
    buf: np.ndarray, n_messages: int, names: Sequence[str], wanted: Sequence[str]
) -> dict[str, np.ndarray] | None:
    """The wanted number columns of `n_messages` concatenated messages; None if the layout
    is not the one `names` describes (then the caller reads message by message)."""
    starts, ends, _ = value_spans(buf)
    if starts.size != n_messages * len(names):
        return None
    starts = starts.reshape(n_messages, len(names))
    ends = ends.reshape(n_messages, len(names))
    out = {}
    for name in wanted:
        j = names.index(name)
        out[name] = to_float(buf, starts[:, j], ends[:, j])
    return out


def hex_bytes(buf: np.ndarray, hex_starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Up to 8 bytes written as lower-case hex at each start: an (n, 8) uint8 array, zero
    after each frame's length."""
    lookup = np.zeros(256, dtype=np.uint8)
    lookup[np.frombuffer(b"0123456789", np.uint8)] = np.arange(10, dtype=np.uint8)
    lookup[np.frombuffer(b"abcdef", np.uint8)] = np.arange(10, 16, dtype=np.uint8)
    lookup[np.frombuffer(b"ABCDEF", np.uint8)] = np.arange(10, 16, dtype=np.uint8)
    padded = np.concatenate([buf, np.zeros(16, dtype=np.uint8)])
    chars = lookup[padded[hex_starts[:, None] + np.arange(16)]]
    data = (chars[:, 0::2] << 4) | chars[:, 1::2]
    data[np.arange(8) >= lengths[:, None]] = 0
    return np.asarray(data, dtype=np.uint8)

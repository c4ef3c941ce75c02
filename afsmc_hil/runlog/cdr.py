"""Fixed-size ROS 2 messages in CDR: the run log's per-cycle and CAN-frame channels.

Pure computation, no I/O. A `FixedMessage` is a flat ROS 2 message definition made of fixed-size
fields only (numbers, `bool`, fixed arrays of them, `builtin_interfaces/Time`). From it come
the three things both sides of the log need, so they cannot drift apart:

- the `ros2msg` schema text the MCAP file carries (Foxglove and ROS 2 tools decode the
  messages with it);
- the packer the writer uses: one `struct.Struct`, CDR little-endian (XCDR1) with the 4-byte
  encapsulation header, every field aligned to its size from the end of that header;
- the numpy structured dtype the analyser reads a whole chunk of messages with, without a
  Python call per message.

`parse_ros2msg` turns schema text back into a `FixedMessage`, so a reader needs nothing but
the file. Field names follow ROS 2's rules (lower case, digits, single underscores).
"""

from __future__ import annotations

import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from afsmc_hil.errors import AfsmcHilError

ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
"""The CDR header of every message: plain CDR, little endian, no options."""
TIME_TYPE = "builtin_interfaces/Time"
_TIME_DEFINITION = "int32 sec\nuint32 nanosec\n"
_DEPENDENCY_RULE = "=" * 80

# ROS 2 type -> (struct code, numpy type, size in bytes)
_PRIMITIVES: dict[str, tuple[str, str, int]] = {
    "bool": ("?", "?", 1),
    "uint8": ("B", "u1", 1),
    "int8": ("b", "i1", 1),
    "uint16": ("H", "<u2", 2),
    "int16": ("h", "<i2", 2),
    "uint32": ("I", "<u4", 4),
    "int32": ("i", "<i4", 4),
    "uint64": ("Q", "<u8", 8),
    "int64": ("q", "<i8", 8),
    "float32": ("f", "<f4", 4),
    "float64": ("d", "<f8", 8),
}
_FIELD_NAME = re.compile(r"^[a-z](?:[a-z0-9]|_(?!_))*(?<!_)$")
_ARRAY = re.compile(r"^([a-z0-9]+)\[([0-9]+)\]$")


class MessageDefinitionError(AfsmcHilError, ValueError):
    """A message definition this module cannot lay out (names the field and the reason)."""


@dataclass(frozen=True, slots=True)
class Field:
    name: str
    type: str  # a primitive, `primitive[N]` or builtin_interfaces/Time
    comment: str = ""


@dataclass(frozen=True, slots=True)
class Column:
    """One number (or fixed array) of the message, as the reader names it."""

    name: str  # `timestamp.sec` for the parts of a Time
    numpy_type: str
    offset: int  # from the start of the message, encapsulation header included
    count: int  # elements: 1, or N of a fixed array


class FixedMessage:
    """A flat ROS 2 message of fixed-size fields, laid out for CDR (see the module docstring)."""

    def __init__(self, name: str, fields: Sequence[Field]) -> None:
        self.name = name
        self.fields = tuple(fields)
        seen: set[str] = set()
        codes = ["4s"]  # the encapsulation header
        columns: list[Column] = []
        pos = 0  # alignment is counted from the end of the header

        def place(column_name: str, ros_type: str, count: int) -> None:
            nonlocal pos
            code, numpy_type, size = _PRIMITIVES[ros_type]
            pad = -pos % size
            if pad:
                codes.append(f"{pad}x")
            pos += pad
            codes.append(f"{count}{code}" if count > 1 else code)
            columns.append(Column(column_name, numpy_type, 4 + pos, count))
            pos += size * count

        for field in self.fields:
            if not _FIELD_NAME.match(field.name):
                raise MessageDefinitionError(
                    f"{name}: field name {field.name!r} is not a ROS 2 field name "
                    "(lower case letters, digits, single inner underscores)"
                )
            if field.name in seen:
                raise MessageDefinitionError(f"{name}: field {field.name!r} defined twice")
            seen.add(field.name)
            if field.type == TIME_TYPE:
                place(f"{field.name}.sec", "int32", 1)
                place(f"{field.name}.nanosec", "uint32", 1)
                continue
            array = _ARRAY.match(field.type)
            base, count = (array.group(1), int(array.group(2))) if array else (field.type, 1)
            if base not in _PRIMITIVES or count < 1:
                raise MessageDefinitionError(
                    f"{name}: field {field.name!r} has type {field.type!r}; only fixed-size "
                    f"types are laid out here ({', '.join(_PRIMITIVES)}, TYPE[N], {TIME_TYPE})"
                )
            place(field.name, base, count)
        self.columns = tuple(columns)
        self.struct = struct.Struct("<" + "".join(codes))
        self.size = self.struct.size
        """Bytes of one message, header included."""
        self.dtype = np.dtype(
            {
                "names": [c.name for c in columns],
                "formats": [
                    c.numpy_type if c.count == 1 else (c.numpy_type, (c.count,)) for c in columns
                ],
                "offsets": [c.offset for c in columns],
                "itemsize": self.size,
            }
        )

    def pack(self, *values: object) -> bytes:
        """One message from its values in field order; a Time is given as (sec, nanosec), an
        array as its N elements, all flattened into the argument list."""
        return self.struct.pack(ENCAPSULATION_CDR_LE, *values)

    def schema_text(self) -> str:
        """The `ros2msg` definition, with builtin_interfaces/Time appended when used."""
        lines = []
        for field in self.fields:
            comment = f"  # {field.comment}" if field.comment else ""
            lines.append(f"{field.type} {field.name}{comment}")
        text = "\n".join(lines) + "\n"
        if any(field.type == TIME_TYPE for field in self.fields):
            text += f"{_DEPENDENCY_RULE}\nMSG: {TIME_TYPE}\n{_TIME_DEFINITION}"
        return text

    def decode(self, data: bytes) -> dict[str, Any]:
        """One message as a dict of column values (for tests and small reads)."""
        if len(data) != self.size:
            raise ValueError(f"{self.name}: {len(data)} bytes, expected {self.size}")
        if data[:4] != ENCAPSULATION_CDR_LE:
            raise ValueError(f"{self.name}: not little-endian CDR (header {data[:4].hex()})")
        row = np.frombuffer(data, dtype=self.dtype)[0]
        return {c.name: row[c.name].tolist() for c in self.columns}


def parse_ros2msg(name: str, text: str) -> FixedMessage:
    """The `FixedMessage` of a `ros2msg` schema as `FixedMessage.schema_text` writes it.

    Raises MessageDefinitionError for anything else: constants, strings, sequences, nested
    types other than builtin_interfaces/Time.
    """
    main, *dependencies = text.split(_DEPENDENCY_RULE)
    for dependency in dependencies:
        body = dependency.strip().splitlines()
        if not body or body[0].strip() != f"MSG: {TIME_TYPE}":
            raise MessageDefinitionError(f"{name}: unsupported dependency {body[:1]}")
    fields = []
    for raw in main.splitlines():
        line, _, comment = raw.partition("#")
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2 or "=" in line:
            raise MessageDefinitionError(f"{name}: cannot read definition line {raw.strip()!r}")
        fields.append(Field(parts[1], parts[0], comment.strip()))
    return FixedMessage(name, fields)

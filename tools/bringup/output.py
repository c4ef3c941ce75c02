"""How subcommands print: JSON when asked (`--json`), else aligned text tables."""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from typing import Any, TextIO

from firmware_protocol import FaultCode, Heartbeat, ParamSpec


def print_json(data: Any, out: TextIO | None = None) -> None:
    """`data` as indented JSON on one document."""
    print(json.dumps(data, indent=2, sort_keys=False), file=out or sys.stdout)


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A plain-text table, columns left-aligned, two spaces apart."""
    cells = [[str(h) for h in headers], *[[str(c) for c in row] for row in rows]]
    widths = [max(len(row[i]) for row in cells) for i in range(len(headers))]
    return "\n".join(
        "  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
        for row in cells
    )


def format_value(spec: ParamSpec, value: int | float) -> str:
    """A parameter value as the user types it back: floats with 7 significant digits."""
    if isinstance(value, float):
        return f"{value:.7g}"
    return str(value)


def heartbeat_fields(heartbeat: Heartbeat) -> dict[str, Any]:
    """The data of a HEARTBEAT, JSON-ready."""
    return {
        "node_id": heartbeat.node_id,
        "state": heartbeat.state.name,
        "fault": heartbeat.fault_code.name,
        "protocol": f"{heartbeat.protocol_major}.{heartbeat.protocol_minor}",
        "wheel_side": heartbeat.wheel_side.name,
        "params_unsaved": heartbeat.params_unsaved,
        "torque_rejects": heartbeat.torque_rejects,
        "temperature_c": heartbeat.temperature_c,
        "supply_voltage_v": heartbeat.supply_voltage_v,
    }


def fault_text(code: FaultCode) -> str:
    return "-" if code is FaultCode.NONE else code.name


def firmware_text(value: int) -> str:
    """FIRMWARE_VERSION as major.minor.patch."""
    return f"{(value >> 16) & 0xFF}.{(value >> 8) & 0xFF}.{value & 0xFF}"


def protocol_text(value: int) -> str:
    """PROTOCOL_VERSION as major.minor."""
    return f"{(value >> 8) & 0xFF}.{value & 0xFF}"


def mapping_lines(data: Mapping[str, object]) -> str:
    """`key: value` lines, keys aligned; floats with 7 significant digits (no `0.1 + 0.2`
    noise: the speeds of the ENCODER signal have a 0.001 step)."""
    width = max((len(k) for k in data), default=0)
    return "\n".join(
        f"{key.ljust(width)}  {f'{value:.7g}' if isinstance(value, float) else value}"
        for key, value in data.items()
    )

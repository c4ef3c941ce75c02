"""`scan`: every driver on the bus, found by its HEARTBEAT, with state, fault and versions."""

from __future__ import annotations

import argparse
from typing import Any

from firmware_protocol import ProtocolVersion, is_compatible

from .errors import BringupError, DriverTimeout
from .host import Host, positive_float
from .output import firmware_text, heartbeat_fields, print_json, table

DEFAULT_LISTEN_S = 0.3
"""Three default heartbeat periods."""


def add_parser(commands: Any, parent: argparse.ArgumentParser) -> None:
    parser = commands.add_parser(
        "scan",
        parents=[parent],
        help="list every driver on the bus",
        description="Listen for HEARTBEATs, then read each driver's firmware version and serial "
        "number.",
    )
    parser.add_argument(
        "--listen",
        type=positive_float,
        default=DEFAULT_LISTEN_S,
        metavar="S",
        help=f"how long to listen for heartbeats (default: {DEFAULT_LISTEN_S} s)",
    )
    parser.set_defaults(run=run)


def scan(host: Host, listen_s: float) -> list[dict[str, Any]]:
    """What each driver heard within `listen_s` says about itself, by node id."""
    host.listen(listen_s)
    found = []
    for node_id in sorted(host.heartbeats):
        entry = heartbeat_fields(host.heartbeats[node_id])
        heartbeat = host.heartbeats[node_id]
        version = ProtocolVersion(heartbeat.protocol_major, heartbeat.protocol_minor)
        entry["compatible"] = is_compatible(version)
        for name in ("firmware_version", "serial_number"):
            try:
                entry[name] = int(host.read(node_id, name))
            except DriverTimeout:
                entry[name] = None  # a driver in BOOT does not answer
        found.append(entry)
    return found


def run(args: argparse.Namespace, host: Host) -> int:
    found = scan(host, args.listen)
    if args.json:
        print_json(found)
    elif found:
        rows = [
            (
                e["node_id"],
                e["wheel_side"].lower(),
                e["state"],
                fault_text_of(e["fault"]),
                "?" if e["firmware_version"] is None else firmware_text(e["firmware_version"]),
                e["protocol"] + ("" if e["compatible"] else " (incompatible)"),
                "?" if e["serial_number"] is None else f"0x{e['serial_number']:08X}",
            )
            for e in found
        ]
        print(table(("node", "wheel", "state", "fault", "firmware", "protocol", "serial"), rows))
    if not found:
        raise BringupError(f"no driver sent a HEARTBEAT within {args.listen:g} s")
    return 0


def fault_text_of(name: str) -> str:
    return "-" if name == "NONE" else name

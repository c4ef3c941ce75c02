"""`save NODE`: SAVE_PARAMETERS, confirmed by a HEARTBEAT without `params_unsaved`."""

from __future__ import annotations

import argparse
from typing import Any

from firmware_protocol import CommandCode, DriverState, FaultCode, Heartbeat

from .errors import BringupError
from .host import Host, node_id_arg
from .output import print_json


def add_parser(commands: Any, parent: argparse.ArgumentParser) -> None:
    parser = commands.add_parser(
        "save",
        parents=[parent],
        help="write the parameters to the driver's non-volatile memory",
    )
    parser.add_argument("node", type=node_id_arg, metavar="NODE")
    parser.set_defaults(run=run)


def save(host: Host, node_id: int) -> Heartbeat:
    """Save the parameters of `node_id`; BringupError if it refuses or fails."""
    host.command(node_id, CommandCode.SAVE_PARAMETERS)

    def settled(h: Heartbeat) -> bool:
        return h.node_id == node_id and (
            not h.params_unsaved
            or h.state is DriverState.ENABLED
            or h.fault_code is FaultCode.PARAMETERS
        )

    heartbeat = host.wait_for(
        Heartbeat, settled, node_id=node_id, what="SAVE_PARAMETERS with a saved HEARTBEAT"
    )
    if heartbeat.state is DriverState.ENABLED:
        raise BringupError(f"node {node_id} is ENABLED: SAVE_PARAMETERS ignored; disable it first")
    if heartbeat.fault_code is FaultCode.PARAMETERS:
        raise BringupError(f"node {node_id}: SAVE_PARAMETERS failed (FAULT PARAMETERS)")
    return heartbeat


def run(args: argparse.Namespace, host: Host) -> int:
    save(host, args.node)
    if args.json:
        print_json({"node_id": args.node, "saved": True})
    else:
        print(f"node {args.node}: parameters saved")
    return 0

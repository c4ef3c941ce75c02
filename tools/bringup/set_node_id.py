"""`set-node-id NODE NEW`: write `node_id`, save, reboot, and find the driver under its new id.

The node id takes effect only after save and reboot (PROTOCOL.md section 8), so the command does
all three unless `--no-reboot`. It refuses an id another driver on the bus already answers to:
one heard by its HEARTBEAT, or one that answers a READ sent to that id (a driver whose
`heartbeat_period_ms` is up to a second long may send no HEARTBEAT while the tool listens).
"""

from __future__ import annotations

import argparse
from typing import Any

from firmware_protocol import CommandCode, DriverState

from .errors import BringupError, DriverTimeout, UsageError
from .host import BOOT_TIMEOUT_S, Host, node_id_arg
from .output import print_json
from .save import save

HEARD_S = 0.3
PROBE_S = 0.2
"""How long a READ sent to the new id waits for an answer (a driver answers within 10 ms; the
request is repeated every 50 ms)."""


def add_parser(commands: Any, parent: argparse.ArgumentParser) -> None:
    parser = commands.add_parser(
        "set-node-id",
        parents=[parent],
        help="give a driver a new node id (write, save, reboot)",
        description=__doc__.split("\n")[0],
    )
    parser.add_argument("node", type=node_id_arg, metavar="NODE", help="its id now")
    parser.add_argument("new", type=node_id_arg, metavar="NEW", help="its id from now on")
    parser.add_argument(
        "--no-reboot", action="store_true", help="write and save only; the id changes at next boot"
    )
    parser.set_defaults(run=run, check=check)


def check(args: argparse.Namespace) -> None:
    if args.node == args.new:
        raise UsageError(f"node {args.node} already has node id {args.new}")


def require_free(host: Host, node_id: int, new: int) -> None:
    """BringupError if a driver other than `node_id` answers to `new`: heard by its HEARTBEAT
    while listening a moment, or answering a READ of `serial_number` sent to `new`."""
    host.listen(HEARD_S)
    if new == node_id:
        return
    taken = new in host.heartbeats
    if not taken:
        try:
            host.read(new, "serial_number", timeout_s=PROBE_S)
            taken = True
        except DriverTimeout:
            pass
        except BringupError:  # answered, with a status other than OK: it is there all the same
            taken = True
    if taken:
        raise BringupError(f"node id {new} is taken: a driver on the bus answers to it")


def run(args: argparse.Namespace, host: Host) -> int:
    node_id, new = args.node, args.new
    require_free(host, node_id, new)
    host.heartbeat(node_id, timeout_s=max(args.timeout, 1.2))
    host.write(node_id, "node_id", new)
    save(host, node_id)
    rebooted = False
    if not args.no_reboot:
        host.command(node_id, CommandCode.REBOOT)
        host.heartbeat(
            new,
            (DriverState.IDLE, DriverState.FAULT),
            what=f"after REBOOT under its new id (was node {node_id})",
            timeout_s=BOOT_TIMEOUT_S,
        )
        rebooted = True
    if args.json:
        print_json({"old_node_id": node_id, "node_id": new, "rebooted": rebooted})
    elif rebooted:
        print(f"node {node_id} is now node {new}")
    else:
        print(f"node {node_id} becomes node {new} at its next boot")
    return 0

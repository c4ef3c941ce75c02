"""`enable`, `disable`, `clear-faults`, `estop`, `reboot`: one COMMAND and the state it leads to.

Each sends one COMMAND frame (to one node, or with `all` to every driver) and then waits for the
HEARTBEAT that shows the outcome: a driver answers every command with a HEARTBEAT at once, also
when it ignores it (PROTOCOL.md section 5), so a refused command is reported with the state the
driver stayed in. `enable` without TORQUE frames lets the watchdog fault the driver after
`watchdog_timeout_ms`: it is for checking the state machine; `spin` and `identify` feed it.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import Any

from firmware_protocol import BROADCAST_NODE_ID, CommandCode, DriverState, Heartbeat

from .errors import BringupError
from .host import BOOT_TIMEOUT_S, Host, node_id_arg
from .output import fault_text, heartbeat_fields, print_json, table

S = DriverState


@dataclass(frozen=True)
class Verb:
    """A subcommand sending one COMMAND."""

    name: str
    command: CommandCode
    expected: tuple[DriverState, ...]
    help: str
    default_all: bool = False


VERBS = (
    Verb("enable", CommandCode.ENABLE, (S.ENABLED,), "IDLE -> ENABLED (torque stays 0)"),
    Verb("disable", CommandCode.DISABLE, (S.IDLE,), "ENABLED -> IDLE, torque to zero"),
    Verb("clear-faults", CommandCode.CLEAR_FAULTS, (S.IDLE,), "FAULT -> IDLE if nothing remains"),
    Verb(
        "estop",
        CommandCode.EMERGENCY_STOP,
        (S.FAULT,),
        "emergency stop: FAULT, torque to zero at once (default: every driver)",
        default_all=True,
    ),
    Verb(
        "reboot", CommandCode.REBOOT, (S.IDLE, S.FAULT), "restart the firmware (not while ENABLED)"
    ),
)


def target_arg(text: str) -> int:
    """A node id, or `all` (0) for every driver."""
    if text.lower() == "all":
        return BROADCAST_NODE_ID
    if text.strip() == "0":
        return BROADCAST_NODE_ID
    return node_id_arg(text)


def add_parser(commands: Any, parent: argparse.ArgumentParser) -> None:
    for verb in VERBS:
        parser = commands.add_parser(verb.name, parents=[parent], help=verb.help)
        parser.add_argument(
            "node",
            type=target_arg,
            nargs="?" if verb.default_all else None,
            default=BROADCAST_NODE_ID if verb.default_all else None,
            metavar="NODE",
            help="driver node id, or 'all'" + (" (default: all)" if verb.default_all else ""),
        )
        parser.set_defaults(run=run, verb=verb)


def outcome(host: Host, node_id: int, verb: Verb, timeout_s: float) -> dict[int, Heartbeat]:
    """Send the command and return each driver's HEARTBEAT in the expected state.

    For one node: that node's, or BringupError naming the state it stayed in. For every driver:
    whichever drivers reached it within `timeout_s`; any that answered otherwise is an error.
    """
    started = time.monotonic()
    host.command(node_id, verb.command)
    if verb.command is CommandCode.REBOOT:
        timeout_s = max(timeout_s, BOOT_TIMEOUT_S)
    deadline = started + timeout_s
    reached: dict[int, Heartbeat] = {}
    last: dict[int, Heartbeat] = {}
    booted: set[int] = set()
    while (remaining := deadline - time.monotonic()) > 0:
        message = host.receive(remaining)
        if not isinstance(message, Heartbeat) or node_id not in (0, message.node_id):
            continue
        last[message.node_id] = message
        if verb.command is CommandCode.REBOOT and message.state is S.BOOT:
            booted.add(message.node_id)
            continue
        if verb.command is CommandCode.REBOOT and message.node_id not in booted:
            if message.state is S.ENABLED:
                break  # ignored while ENABLED
            continue  # a heartbeat sent before the reboot
        if message.state in verb.expected:
            reached[message.node_id] = message
            if node_id != 0:
                return reached
    if node_id != 0:
        seen = last.get(node_id)
        if seen is None:
            raise BringupError(
                f"node {node_id} did not answer {verb.command.name} within {timeout_s:g} s"
            )
        raise BringupError(_refused(verb, seen))
    refused = [h for n, h in last.items() if n not in reached]
    if refused:
        raise BringupError("; ".join(_refused(verb, h) for h in refused))
    if not reached:
        raise BringupError(f"no driver answered {verb.command.name} within {timeout_s:g} s")
    return reached


def _refused(verb: Verb, heartbeat: Heartbeat) -> str:
    wanted = " or ".join(s.name for s in verb.expected)
    fault = "" if heartbeat.fault_code.name == "NONE" else f" ({heartbeat.fault_code.name})"
    hint = ""
    if verb.command is CommandCode.ENABLE and heartbeat.state is S.FAULT:
        hint = "; run clear-faults first"
    elif verb.command is CommandCode.CLEAR_FAULTS:
        hint = "; the fault condition remains"
    return (
        f"node {heartbeat.node_id}: {verb.command.name} left it in "
        f"{heartbeat.state.name}{fault}, not {wanted}{hint}"
    )


def run(args: argparse.Namespace, host: Host) -> int:
    verb: Verb = args.verb
    reached = outcome(host, args.node, verb, args.timeout)
    if args.json:
        print_json([heartbeat_fields(h) for _, h in sorted(reached.items())])
        return 0
    rows = [(n, h.state.name, fault_text(h.fault_code)) for n, h in sorted(reached.items())]
    print(table(("node", "state", "fault"), rows))
    if verb.command is CommandCode.ENABLE:
        print("without TORQUE frames the watchdog faults the driver after watchdog_timeout_ms")
    return 0

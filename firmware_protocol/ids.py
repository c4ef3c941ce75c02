"""Arbitration identifiers: fixed ones for host messages, ``base + node_id`` for per-driver ones.

Pure computation, no I/O.
"""

from __future__ import annotations

from .errors import RangeError, UnknownIdError

NODE_ID_MIN = 1
NODE_ID_MAX = 31
BROADCAST_NODE_ID = 0
DEFAULT_LEFT_NODE_ID = 1
DEFAULT_RIGHT_NODE_ID = 2

COMMAND_ID = 0x000
SYNC_ID = 0x001
TORQUE_ID = 0x002
TRUE_POSE_ID = 0x7F0

FAULT_BASE = 0x020
ENCODER_BASE = 0x040
PARAM_REQUEST_BASE = 0x060
PARAM_RESPONSE_BASE = 0x080
HEARTBEAT_BASE = 0x0A0

NODE_BASES = {
    "FAULT": FAULT_BASE,
    "ENCODER": ENCODER_BASE,
    "PARAM_REQUEST": PARAM_REQUEST_BASE,
    "PARAM_RESPONSE": PARAM_RESPONSE_BASE,
    "HEARTBEAT": HEARTBEAT_BASE,
}
"""Per-driver message name -> identifier base; the identifier of node n is ``base + n``."""

FIXED_IDS = {"COMMAND": COMMAND_ID, "SYNC": SYNC_ID, "TORQUE": TORQUE_ID, "TRUE_POSE": TRUE_POSE_ID}
"""Messages with one identifier whatever the node ids."""

_NODE_MASK = 0x1F


def check_node_id(node_id: int, message: str = "NODE") -> int:
    """Return ``node_id`` if it is a valid driver node id (1..31), else raise RangeError."""
    if not _is_int(node_id):
        raise RangeError(message, "node_id", node_id, reason="is not an integer")
    if not NODE_ID_MIN <= node_id <= NODE_ID_MAX:
        raise RangeError(message, "node_id", node_id, NODE_ID_MIN, NODE_ID_MAX)
    return node_id


def node_message_id(message: str, node_id: int) -> int:
    """Identifier of the per-driver ``message`` (e.g. ``"ENCODER"``) of ``node_id``."""
    return NODE_BASES[message] + check_node_id(node_id, message)


def fault_id(node_id: int) -> int:
    """Identifier of the FAULT frame of ``node_id``."""
    return FAULT_BASE + check_node_id(node_id, "FAULT")


def encoder_id(node_id: int) -> int:
    """Identifier of the ENCODER frame of ``node_id``."""
    return ENCODER_BASE + check_node_id(node_id, "ENCODER")


def param_request_id(node_id: int) -> int:
    """Identifier of a PARAM_REQUEST to ``node_id``."""
    return PARAM_REQUEST_BASE + check_node_id(node_id, "PARAM_REQUEST")


def param_response_id(node_id: int) -> int:
    """Identifier of a PARAM_RESPONSE from ``node_id``."""
    return PARAM_RESPONSE_BASE + check_node_id(node_id, "PARAM_RESPONSE")


def heartbeat_id(node_id: int) -> int:
    """Identifier of the HEARTBEAT of ``node_id``."""
    return HEARTBEAT_BASE + check_node_id(node_id, "HEARTBEAT")


def split_node_id(arbitration_id: int) -> tuple[str, int]:
    """``(message name, node id)`` of a per-driver identifier, else UnknownIdError."""
    node_id = arbitration_id & _NODE_MASK
    base = arbitration_id - node_id
    if node_id >= NODE_ID_MIN:
        for name, message_base in NODE_BASES.items():
            if message_base == base:
                return name, node_id
    raise UnknownIdError(arbitration_id, "per-driver")


def _is_int(value: object) -> bool:
    return isinstance(value, int)


def message_of_id(arbitration_id: int) -> str:
    """The protocol message name an identifier carries, else UnknownIdError."""
    for name, fixed_id in FIXED_IDS.items():
        if fixed_id == arbitration_id:
            return name
    try:
        return split_node_id(arbitration_id)[0]
    except UnknownIdError:
        raise UnknownIdError(arbitration_id) from None

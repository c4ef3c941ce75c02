"""Whether this machine has a SocketCAN vcan0 that carries frames, and if not, why not."""

from __future__ import annotations

import socket
from pathlib import Path

VCAN_CHANNEL = "vcan0"
ARPHRD_CAN = 280
IFF_UP = 0x1


def missing_vcan_reason(channel: str = VCAN_CHANNEL) -> str | None:
    """Why `channel` cannot carry frames here, or None when it can."""
    interface = Path("/sys/class/net") / channel
    if not interface.exists():
        return (
            f"no SocketCAN interface {channel} here ({interface} is missing); "
            "`make test-vcan` runs these tests in a VM that has one"
        )
    link_type = int((interface / "type").read_text())
    if link_type != ARPHRD_CAN:
        return f"{channel} is not a CAN interface (link type {link_type}, CAN is {ARPHRD_CAN})"
    if not int((interface / "flags").read_text(), 16) & IFF_UP:
        return f"{channel} is down: `ip link set up {channel}`"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as error:
        return f"this kernel opens no CAN_RAW socket: {error}"
    return None

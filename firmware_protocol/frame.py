"""The protocol's own CAN frame type; conversion to a bus library's message happens at the edge.

Pure computation, no I/O.
"""

from __future__ import annotations

from typing import NamedTuple


class Frame(NamedTuple):
    """A classic CAN data frame: an 11-bit identifier and 0 to 8 data bytes."""

    arbitration_id: int
    data: bytes

    def __repr__(self) -> str:
        return f"Frame(0x{self.arbitration_id:03X}, {self.data.hex()!r})"

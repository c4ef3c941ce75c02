"""The file descriptors this process has open, from /proc."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def descriptors_of(path: str | Path) -> int:
    """How many descriptors this process has open on `path`."""
    count = 0
    for entry in Path("/proc/self/fd").iterdir():
        with contextlib.suppress(OSError):  # the descriptor of the listing itself
            count += os.readlink(entry) == str(path)
    return count


def sockets_open() -> int:
    """How many sockets this process has open."""
    count = 0
    for entry in Path("/proc/self/fd").iterdir():
        with contextlib.suppress(OSError):  # the descriptor of the listing itself
            count += os.readlink(entry).startswith("socket:")
    return count

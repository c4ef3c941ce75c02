"""Waiting on the wall clock for a thread of this process to do something."""

from __future__ import annotations

import time
from collections.abc import Callable

WAIT_S = 5.0
"""The longest a test waits for a thread of this process to do something (start, answer, count
a frame): milliseconds on a quiet machine, but a loaded one may not run the thread for a while."""


def wait_until(condition: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
    """Whether `condition()` came to hold within `timeout_s` of wall time (polled)."""
    end_s = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > end_s:
            return False
        time.sleep(0.005)
    return True

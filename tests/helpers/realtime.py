"""What this process may do in real time here, for the tests that need it."""

from __future__ import annotations

import os


def may_use_fifo() -> bool:
    """Whether this process may switch to SCHED_FIFO (CAP_SYS_NICE or an RLIMIT_RTPRIO); it
    is left with the policy it had."""
    before = (os.sched_getscheduler(0), os.sched_getparam(0))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, *before)
    return True

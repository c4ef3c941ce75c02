"""SIGINT, SIGTERM and SIGHUP as a request for the daemon's safe stop."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from typing import Protocol


class Stoppable(Protocol):
    """What the signals act on: a run that can be asked to come to its safe stop."""

    def request_stop(self) -> None: ...


@contextlib.contextmanager
def stop_signals(daemon: Stoppable) -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP start the daemon's safe stop while inside the block.

    SIGHUP is a terminal that went away (a dropped SSH session): its default would end the
    process with the torque of the last cycle still applied until the drivers' watchdogs trip.
    A SIGHUP that the process was started ignoring (`nohup`) stays ignored: the run was meant
    to outlive the terminal.
    """

    def stop(_signum: int, _frame: object) -> None:
        daemon.request_stop()

    signals = [signal.SIGINT, signal.SIGTERM]
    if signal.getsignal(signal.SIGHUP) != signal.SIG_IGN:
        signals.append(signal.SIGHUP)
    previous = {s: signal.signal(s, stop) for s in signals}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)

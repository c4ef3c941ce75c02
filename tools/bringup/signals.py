"""How a signal ends a command: `Interrupted`, raised so that the way out still runs.

`kill` (SIGTERM) and a dropped SSH session (SIGHUP) would end the process where it stands, its
`--log` file without the index and footer that make it readable. `EndingSignals` makes them
raise `Interrupted` instead, as Ctrl-C raises KeyboardInterrupt, for the whole of a command,
so that the log is closed on the way out and the command exits 143 or 129. While the log is
opened or closed (`deferred`), a signal, Ctrl-C too (a second Ctrl-C while a monitor closes
its log), is held and raised once that is done: a log is never left half written. A motion
sets handlers of its own inside (`cycle.stop_signals_set`).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

ENDING_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""Ctrl-C (a KeyboardInterrupt, as Python's own handler raises), `kill` and a lost terminal
(`Interrupted`)."""


class Interrupted(KeyboardInterrupt):
    """A stop signal ended a command (a motion: once the drivers are at zero torque and
    disabled)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)

    @property
    def exit_code(self) -> int:
        """The shell's convention for a process ended by a signal: 128 + its number."""
        return 128 + self.signum


class EndingSignals:
    """SIGINT as KeyboardInterrupt, SIGTERM and SIGHUP as `Interrupted` while `installed`;
    each held while `deferred`."""

    def __init__(self) -> None:
        self._deferring = 0
        self._pending: int | None = None

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self._deferring:
            if self._pending is None:
                self._pending = signum
            return
        _raise(signum)

    @contextmanager
    def installed(self) -> Iterator[None]:
        """The handlers set (main thread only; an ignored signal stays ignored, as under
        nohup), the previous ones back on the way out."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous: dict[signal.Signals, signal.Handlers | Callable[..., object] | int] = {}
        try:
            for signum in ENDING_SIGNALS:
                if signal.getsignal(signum) is signal.SIG_IGN:
                    continue
                # None: a handler not installed from Python; the default is the best stand-in.
                previous[signum] = signal.signal(signum, self._handler) or signal.SIG_DFL
            yield
        finally:
            for signum, handler_before in previous.items():
                signal.signal(signum, handler_before)

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """A signal while inside is raised at the end, once what is inside is done (unless it
        failed: its error goes on)."""
        self._deferring += 1
        try:
            yield
        finally:
            self._deferring -= 1
        if not self._deferring and self._pending is not None:
            signum, self._pending = self._pending, None
            _raise(signum)


def _raise(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum)

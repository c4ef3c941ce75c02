"""The daemon's duties to the service manager after each cycle: READY once armed, the watchdog
ping while healthy, a STATUS line once a second (sd_notify, `afsmc_hil.daemon.sd_notify`)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from afsmc_hil.daemon.sd_notify import Notifier


class Supervision:
    """What has been said to the service manager in this run, and what is due."""

    def __init__(
        self,
        notifier: Notifier,
        status_every: int,
        status_line: Callable[[], str],
        warn: Callable[[str], None],
    ) -> None:
        self.notifier = notifier
        self.status_every = status_every  # cycles between two STATUS lines: one second
        self._status_line = status_line
        self._warn = warn
        self._status_due = 0  # the deadline index of the next STATUS (overruns skip some)
        self._last_watchdog_s = -math.inf
        self._ready_pending = False  # READY=1 not yet taken by the service manager
        self._warned = False

    def armed(self) -> None:
        """Both drives are enabled: READY=1 (again later if the socket refused it)."""
        notifier = self.notifier
        self._ready_pending = notifier.enabled and not notifier.ready(self._status_line())

    def after_cycle(self, cycle: int, healthy: bool) -> None:
        """`healthy`: armed or tracking, this deadline met, both drives' heartbeats fresh."""
        notifier = self.notifier
        if not notifier.enabled:
            return
        now_s = time.monotonic()
        interval = notifier.watchdog_interval_s
        # A ping the socket refused goes again next cycle: the next one due would come a
        # whole WatchdogSec after the last that arrived, as systemd kills. systemd arms its
        # watchdog at READY=1, so none is due before ARMED.
        if (
            interval is not None
            and healthy
            and now_s - self._last_watchdog_s >= interval
            and notifier.watchdog()
        ):
            self._last_watchdog_s = now_s
        if cycle >= self._status_due:
            self._status_due = cycle + self.status_every
            if self._ready_pending and healthy:
                # READY=1 goes once; one the manager's socket refused (full, at a busy boot)
                # would leave systemd waiting for it until the start timed out.
                self._ready_pending = not notifier.ready(self._status_line())
            else:
                notifier.status(self._status_line())
        if notifier.last_error is not None and not self._warned:
            self._warned = True
            self._warn(
                f"cannot notify the service manager at NOTIFY_SOCKET={notifier.socket_name}: "
                f"{notifier.last_error}; it does not see READY, WATCHDOG or STATUS from this "
                "daemon while that lasts"
            )

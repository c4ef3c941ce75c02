"""systemd's notification protocol (sd_notify) over the NOTIFY_SOCKET datagram socket.

Written from the protocol itself rather than libsystemd so that the daemon needs no C library:
each notification is one datagram of newline-separated `KEY=VALUE` assignments sent to the
AF_UNIX socket named by `$NOTIFY_SOCKET` (a leading `@` means the abstract namespace).
Outside systemd (no `$NOTIFY_SOCKET`) every call is a cheap no-op.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping

_SEPARATORS_TO_SPACES = str.maketrans({"\n": " ", "\r": " ", "\0": " "})
"""systemd ends an assignment at a newline or a carriage return, so one inside a value (a fault
message in STATUS) would cut the status short and send the rest as assignments of its own; and
it ignores a whole message that holds a NUL byte (STOPPING=1 with it)."""


class Notifier:
    """Sends READY=1, WATCHDOG=1, STATUS=..., STOPPING=1 to the service manager."""

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self.socket_name = env.get("NOTIFY_SOCKET", "")
        self._address = _socket_address(self.socket_name)
        self._socket: socket.socket | None = None
        if self._address is not None:
            self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            # Never block the control loop on a slow or stuck service manager.
            self._socket.setblocking(False)
        self.watchdog_interval_s = _watchdog_interval_s(env)
        self.send_errors = 0
        self.last_error: OSError | None = None
        """Why the last notification that failed was not sent."""

    @property
    def enabled(self) -> bool:
        """True when a service manager listens."""
        return self._socket is not None

    def notify(self, **fields: str | int) -> bool:
        """Send one notification, e.g. `notify(READY=1, STATUS="armed")`; False if not sent.

        A full or vanished socket must never stop the control loop, so errors are counted,
        not raised.
        """
        if self._socket is None or self._address is None:
            return False
        payload = "\n".join(
            f"{key}={value}".translate(_SEPARATORS_TO_SPACES) for key, value in fields.items()
        ).encode()
        try:
            self._socket.sendto(payload, self._address)
        except OSError as exc:
            self.send_errors += 1
            self.last_error = exc
            return False
        return True

    def ready(self, status: str) -> bool:
        return self.notify(READY=1, STATUS=status)

    def watchdog(self) -> bool:
        return self.notify(WATCHDOG=1)

    def status(self, status: str) -> bool:
        return self.notify(STATUS=status)

    def stopping(self, status: str) -> bool:
        return self.notify(STOPPING=1, STATUS=status)

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None


def _socket_address(value: str) -> str | bytes | None:
    if not value:
        return None
    if value.startswith("@"):
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    return None  # systemd also allows vsock addresses; a robot computer does not use them


def _watchdog_interval_s(env: Mapping[str, str]) -> float | None:
    """Half of WATCHDOG_USEC (systemd's advice), when the watchdog is meant for this process."""
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    pid = env.get("WATCHDOG_PID")
    if pid and pid != str(os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 2e6 if value > 0 else None

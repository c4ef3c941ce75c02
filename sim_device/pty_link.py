"""A pseudo-terminal pair carrying the protocol's serial framing, as a driver on a UART would.

`open_pty_link()` opens a pty pair, puts its terminal side in raw mode (no echo, no line
editing: the framing is binary) and returns a `SerialTransport` on the controlling side plus the
path of the terminal side (`/dev/pts/N`). A client opens that path with pyserial and talks to the
emulator as to a driver on a serial port. The emulator keeps the terminal side open itself, so
the link survives clients coming and going; while no client reads, frames the full buffer cannot
take are counted as send errors and dropped, as on a UART nobody listens to. Opening a port,
pyserial discards what is waiting to be read: a client that opens the path after the emulator
booted misses the boot heartbeats (a host in lockstep asks for HEARTBEATs again, as the daemon
does with a DISABLE; in real time they come every heartbeat period anyway).
"""

from __future__ import annotations

import array
import contextlib
import fcntl
import os
import select
import termios
import tty

from afsmc_hil.transport import SerialTransport, TransportError


class PtyPort:
    """The controlling side of a pty, with the part of pyserial's `Serial` that
    `SerialTransport` uses: `fileno`, `read`, `write`, `in_waiting`, `timeout`, `port`, `close`."""

    def __init__(self, controller_fd: int, terminal_fd: int, terminal_path: str) -> None:
        self._fd = controller_fd
        self._terminal_fd = terminal_fd
        self.port = terminal_path
        self.timeout: float | None = 0.0
        os.set_blocking(controller_fd, False)

    def fileno(self) -> int:
        """The controlling side's descriptor (non-blocking), for select."""
        return self._fd

    @property
    def in_waiting(self) -> int:
        """Bytes ready to read."""
        count = array.array("i", [0])
        fcntl.ioctl(self._fd, termios.FIONREAD, count)
        return count[0]

    def read(self, size: int = 1) -> bytes:
        """Up to `size` bytes, waiting at most `timeout` seconds (None: for ever) for the first."""
        ready, _, _ = select.select([self._fd], [], [], self.timeout)
        if not ready:
            return b""
        try:
            return os.read(self._fd, size)
        except BlockingIOError:
            return b""

    def write(self, data: bytes) -> int:
        """Write all of `data` or raise OSError: a partial packet would only be garbage."""
        written = os.write(self._fd, data)
        if written != len(data):
            raise OSError(f"pty buffer full: wrote {written} of {len(data)} bytes")
        return written

    def close(self) -> None:
        for fd in (self._fd, self._terminal_fd):
            with contextlib.suppress(OSError):
                os.close(fd)


def open_pty_link() -> tuple[SerialTransport, str]:
    """A serial transport on a new pty pair, and the device path a client opens.

    TransportError when the system gives no pty (none left, /dev/pts not mounted).
    """
    try:
        controller_fd, terminal_fd = os.openpty()
    except OSError as exc:
        raise TransportError(f"cannot open a pseudo-terminal: {exc}") from exc
    try:
        tty.setraw(terminal_fd)
        path = os.ttyname(terminal_fd)
    except (OSError, termios.error) as exc:
        for fd in (controller_fd, terminal_fd):
            os.close(fd)
        raise TransportError(f"cannot set up the pseudo-terminal: {exc}") from exc
    return SerialTransport(PtyPort(controller_fd, terminal_fd, path)), path

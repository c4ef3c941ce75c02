"""`afsmc-sim --serial-pty` as a process with a client on the device path it prints, what
arrives on that client, and how the process ends on a signal."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager

from afsmc_hil.transport import SerialTransport
from firmware_protocol import Message, decode
from sim_device.pty_link import PtyPort
from tests.helpers.console_scripts import script


class DevicePort(PtyPort):
    """The emulator's device path opened as pyserial opens a port (read and write, not the
    controlling terminal, non-blocking) but without the input flush of pyserial's `open`: what
    the emulator sent before the open, its boot heartbeats, is still there to read. A pyserial
    client that opens the path after the emulator booted finds none of it, and whether the boot
    comes first depends on how the two processes are scheduled."""

    def __init__(self, path: str) -> None:
        super().__init__(os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK), -1, path)

    def close(self) -> None:
        os.close(self.fileno())


@contextmanager
def emulator_process(*args: str) -> Iterator[tuple[subprocess.Popen[str], SerialTransport]]:
    """`afsmc-sim --serial-pty ARGS` and a client on the device path it prints."""
    process = subprocess.Popen(
        [script("afsmc-sim"), "--serial-pty", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    client: SerialTransport | None = None
    try:
        assert process.stdout is not None
        path = process.stdout.readline().strip()
        assert path.startswith("/dev/"), f"no device path printed: {path!r}"
        client = SerialTransport(DevicePort(path))
        yield process, client
    finally:
        if client is not None:
            client.close()
        if process.poll() is None:
            process.kill()
        process.communicate(timeout=10)


def collect(client: SerialTransport, duration_s: float, until: int = 0) -> list[Message]:
    """What arrives in `duration_s`, or as soon as `until` messages have."""
    received: list[Message] = []
    end_s = time.monotonic() + duration_s
    while (left_s := end_s - time.monotonic()) > 0 and (until == 0 or len(received) < until):
        frame = client.recv(min(left_s, 0.1))
        if frame is not None:
            received.append(decode(frame))
    return received


def stopped_with(process: subprocess.Popen[str], signum: int) -> tuple[int, str]:
    """Send `signum` and wait for the process to end; its exit code and stderr."""
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=10)
    return process.returncode, stderr

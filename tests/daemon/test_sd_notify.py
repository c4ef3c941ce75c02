"""sd_notify against a real AF_UNIX datagram socket standing in for systemd."""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from afsmc_hil.daemon.sd_notify import Notifier


@pytest.fixture
def manager(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(2.0)
    yield sock, path
    sock.close()


def test_notifications_arrive_as_newline_separated_assignments(
    manager: tuple[socket.socket, str],
) -> None:
    sock, path = manager
    notifier = Notifier({"NOTIFY_SOCKET": path})
    assert notifier.enabled
    assert notifier.ready("state=ARMED")
    assert notifier.watchdog()
    assert notifier.stopping("state=STOPPING")
    assert sock.recv(4096) == b"READY=1\nSTATUS=state=ARMED"
    assert sock.recv(4096) == b"WATCHDOG=1"
    assert sock.recv(4096) == b"STOPPING=1\nSTATUS=state=STOPPING"
    notifier.close()


def test_a_newline_in_a_status_does_not_make_an_assignment_of_its_own(
    manager: tuple[socket.socket, str],
) -> None:
    sock, path = manager
    notifier = Notifier({"NOTIFY_SOCKET": path})
    assert notifier.stopping("state=FAULT internal error: OSError: first line\nREADY=1")
    assert (
        sock.recv(4096)
        == b"STOPPING=1\nSTATUS=state=FAULT internal error: OSError: first line READY=1"
    )
    notifier.close()


def test_a_carriage_return_or_nul_in_a_status_leaves_one_status_that_systemd_takes(
    manager: tuple[socket.socket, str],
) -> None:
    """systemd splits assignments at a carriage return as at a newline, and ignores a whole
    message that holds a NUL byte."""
    sock, path = manager
    notifier = Notifier({"NOTIFY_SOCKET": path})
    assert notifier.stopping("state=FAULT bus failure: cannot write\r\nREADY=1\0 end")
    assert (
        sock.recv(4096) == b"STOPPING=1\nSTATUS=state=FAULT bus failure: cannot write  READY=1  end"
    )
    notifier.close()


def test_abstract_socket_names_are_supported() -> None:
    name = f"afsmc-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(2.0)
    try:
        Notifier({"NOTIFY_SOCKET": "@" + name}).status("hello")
        assert sock.recv(4096) == b"STATUS=hello"
    finally:
        sock.close()


def test_without_a_service_manager_every_call_is_a_no_op() -> None:
    notifier = Notifier({})
    assert not notifier.enabled
    assert not notifier.ready("x")
    assert notifier.watchdog_interval_s is None


def test_a_vanished_manager_is_counted_not_raised(tmp_path: Path) -> None:
    with contextlib.closing(Notifier({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})) as notifier:
        assert not notifier.watchdog()
        assert notifier.send_errors == 1


def test_a_full_manager_socket_never_blocks_the_sender(
    manager: tuple[socket.socket, str],
) -> None:
    _sock, path = manager
    with contextlib.closing(Notifier({"NOTIFY_SOCKET": path})) as notifier:
        for _ in range(10_000):  # nobody reads: the socket's queue fills up
            notifier.watchdog()
        assert notifier.send_errors > 0


def test_watchdog_interval_is_half_of_watchdog_usec_for_this_process() -> None:
    mine = Notifier({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())})
    assert mine.watchdog_interval_s == pytest.approx(1.0)
    other = Notifier({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"})
    assert other.watchdog_interval_s is None

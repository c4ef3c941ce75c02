"""sd_notify when the service manager's socket does not take the notifications: a NOTIFY_SOCKET
that names nothing, or a socket that is full (a busy boot)."""

from __future__ import annotations

import contextlib
import socket
from pathlib import Path

from afsmc_hil.daemon.loop import ControlDaemon, DaemonState
from afsmc_hil.daemon.sd_notify import Notifier
from afsmc_hil.emulation.harness import run_on_emulator
from sim_device.emulator import RobotEmulator
from tests.helpers.daemon_config import config


def test_a_notify_socket_that_names_nothing_is_a_warning_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "no-such.sock"
    lines: list[str] = []
    with contextlib.closing(Notifier({"NOTIFY_SOCKET": str(path)})) as notifier:
        run = run_on_emulator(
            config(loop={"duration_s": 0.5}), notifier=notifier, report=lines.append
        )
    assert run.result.state is DaemonState.DONE, run.result.message
    warnings = [w for w in run.result.warnings if "service manager" in w]
    assert len(warnings) == 1
    assert f"NOTIFY_SOCKET={path}" in warnings[0] and "No such file" in warnings[0]
    assert f"warning: {warnings[0]}" in lines


def test_a_ready_the_full_manager_socket_refused_is_sent_again(tmp_path: Path) -> None:
    path = str(tmp_path / "notify.sock")
    manager = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    manager.bind(path)
    manager.setblocking(False)
    filler = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    filler.setblocking(False)
    try:
        while True:  # nobody has read yet: the manager's queue is full
            filler.sendto(b"STATUS=filler", path)
    except BlockingIOError:
        pass
    received: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                received.append(manager.recv(4096))
            except BlockingIOError:
                return

    notifier = Notifier({"NOTIFY_SOCKET": path})

    def on_state(line: str) -> None:
        if line.startswith("RUNNING"):  # the READY=1 of ARMED has been refused by now
            drain()

    try:
        run = run_on_emulator(config(loop={"duration_s": 2.0}), notifier=notifier, report=on_state)
        drain()
    finally:
        notifier.close()
        manager.close()
        filler.close()
    assert run.result.state is DaemonState.DONE, run.result.message
    ready = [m for m in received if m.startswith(b"READY=1")]
    assert len(ready) == 1
    assert b"state=RUNNING" in ready[0]


class _FirstPingRefused(Notifier):
    """A manager whose socket refuses the first WATCHDOG=1; notes the cycle of each attempt."""

    def __init__(self, path: str) -> None:
        # The watchdog interval is half an hour: only the first ping is ever due.
        super().__init__({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": str(3600 * 10**6)})
        self.daemon: ControlDaemon | None = None
        self.ping_cycles: list[int] = []

    def watchdog(self) -> bool:
        assert self.daemon is not None
        self.ping_cycles.append(self.daemon._cycle)
        if len(self.ping_cycles) == 1:
            self.send_errors += 1
            return False
        return super().watchdog()


def test_a_watchdog_ping_the_manager_socket_refused_is_sent_again_next_cycle(
    tmp_path: Path,
) -> None:
    path = str(tmp_path / "notify.sock")
    manager = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    manager.bind(path)
    notifier = _FirstPingRefused(path)

    def attach(daemon: ControlDaemon, _emulator: RobotEmulator) -> None:
        notifier.daemon = daemon  # it notes the cycle of each ping

    try:
        run = run_on_emulator(
            config(loop={"duration_s": 0.5}), notifier=notifier, before_run=attach
        )
    finally:
        notifier.close()
        manager.close()
    assert run.result.state is DaemonState.DONE, run.result.message
    first, *again = notifier.ping_cycles
    assert again == [first + 1]

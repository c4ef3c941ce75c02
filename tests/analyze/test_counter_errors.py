"""ENCODERs with a good CRC and the wrong E2E counter (replays, a forger on the bus) are
rejected, and counted apart from the CRC rejections: in the daemon's timing summary, its
STATUS line and the report, which counts them again from the logged frames."""

from __future__ import annotations

import contextlib
import json
import socket
from pathlib import Path

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.daemon.sd_notify import Notifier
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.transport import Transport
from firmware_protocol import SYNC_ID, Frame, encoder_id
from tests.helpers.analyze_cli import analyze

REPLAYS = 20


class ReplaysEncoders:
    """The daemon's transport on a bus where, from the 100th SYNC on, each of the right
    driver's ENCODERs is followed by a copy of its previous one: a valid CRC and the counter
    of the cycle before (REPLAYS of them)."""

    def __init__(self, inner: Transport) -> None:
        self.inner = inner
        self.syncs = 0
        self.replayed = 0
        self._previous: Frame | None = None
        self._queued: Frame | None = None

    @property
    def rejected(self) -> int:
        return self.inner.rejected

    def send(self, frame: Frame) -> None:
        self.syncs += frame.arbitration_id == SYNC_ID
        self.inner.send(frame)

    def recv(self, timeout_s: float | None) -> Frame | None:
        if self._queued is not None:
            replay, self._queued = self._queued, None
            return replay
        frame = self.inner.recv(timeout_s)
        if frame is not None and frame.arbitration_id == encoder_id(2):
            if self.syncs >= 100 and self.replayed < REPLAYS and self._previous is not None:
                self._queued = self._previous
                self.replayed += 1
            self._previous = frame
        return frame

    def close(self) -> None:
        self.inner.close()


def test_counter_rejections_are_counted_in_the_summary_status_and_report(
    tmp_path: Path,
) -> None:
    status_socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    status_socket.bind(str(tmp_path / "notify.sock"))
    status_socket.setblocking(False)
    spies: list[ReplaysEncoders] = []

    def replays(inner: Transport) -> ReplaysEncoders:
        spies.append(ReplaysEncoders(inner))
        return spies[0]

    cfg = config_for_scenario(
        "paper-circle", bus={"interface": "virtual"}, loop={"duration_s": 2.0}
    )
    with contextlib.closing(Notifier({"NOTIFY_SOCKET": str(tmp_path / "notify.sock")})) as notifier:
        run = run_on_emulator(
            cfg, wrap_transport=replays, notifier=notifier, log_dir=tmp_path / "logs"
        )
    statuses = []
    while True:
        try:
            statuses.append(status_socket.recv(4096).decode())
        except BlockingIOError:
            break
    status_socket.close()

    assert run.result.state is DaemonState.DONE, run.result.message
    assert spies[0].replayed == REPLAYS
    assert run.result.timing["counter_errors"] == REPLAYS
    assert run.result.timing["crc_errors"] == 0
    assert run.result.timing["encoder_misses"] == 0  # each real ENCODER was taken
    last_status = [m for m in statuses if m.startswith("STATUS=")][-1]
    assert f"crc_errors=0 counter_errors={REPLAYS}" in last_status, last_status

    assert run.log_path is not None
    code, out, err = analyze("report", str(run.log_path), "--out", str(tmp_path / "r"), "--json")
    assert code == 0, err
    record = json.loads(out)
    assert record["timing"]["counter_errors"] == REPLAYS  # the daemon's count
    assert record["frames"]["counter_rejections"] == REPLAYS  # counted again from the log
    assert record["frames"]["crc_rejections"] == 0

    code, _out, err = analyze("check", str(run.log_path), "--max-counter-errors", "0")
    assert code == 1
    assert "counter" in err or "counter" in _out

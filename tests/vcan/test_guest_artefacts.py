"""Host-side checks of what the guest steps of `make test-vcan` left in AFSMC_VCAN_ARTEFACTS.

vcan/run_guest.py runs this file on the host after the VM has exited; elsewhere it is skipped.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import can
import cantools
import pytest
from cantools.database.can import Database
from mcap.reader import make_reader
from mcap.summary import Summary

from afsmc_hil.runlog import TOPIC_POSE_TRUE
from tests.helpers.candump import read_candump_log
from tests.helpers.vcan_bus_checks import WATCHDOG_CODE, decode_capture, e2e_ids, watchdog_faults
from tests.helpers.vcan_daemon_runs import (
    CAPTURE,
    DRIVER_WATCHDOG_MS,
    HEARTBEAT_PERIOD_S,
    KIND_EMULATOR_STOP,
    KIND_SIGKILL,
    KIND_TRACKING,
    RATE_HZ,
    SETTLE_BAND_M,
    TRACKING_RUNNING_S,
    RunRecord,
    find_runs,
)

REPO = Path(__file__).resolve().parents[2]
DBC_PATH = REPO / "firmware_protocol" / "afsmc_drive.dbc"
NODE_IDS = (1, 2)
WATCHDOG_REPORT = "watchdog-latency.json"


@pytest.fixture
def guest_artefacts() -> Path:
    root = os.environ.get("AFSMC_VCAN_ARTEFACTS")
    if not root:
        pytest.skip("AFSMC_VCAN_ARTEFACTS is not set: vcan/run_guest.py runs this after the VM")
    return Path(root)


def test_guest_captures_parse_as_python_can_reads_them(guest_artefacts: Path) -> None:
    captures = sorted(guest_artefacts.glob("tests/*/candump.log"))
    assert captures, f"no tests/*/candump.log in {guest_artefacts}"
    for capture in captures:
        ours = read_candump_log(capture)
        assert ours, f"{capture} is empty"
        with can.CanutilsLogReader(capture) as reader:
            theirs = list(reader)
        assert [
            (f.timestamp_s, f.channel, f.can_id, f.is_extended_id, f.is_remote_frame, f.dlc, f.data)
            for f in ours
        ] == [
            (
                m.timestamp,
                m.channel,
                m.arbitration_id,
                m.is_extended_id,
                m.is_remote_frame,
                m.dlc,
                bytes(m.data),
            )
            for m in theirs
        ], capture


@pytest.fixture(scope="module")
def dbc() -> Database:
    database = cantools.database.load_file(str(DBC_PATH))
    assert isinstance(database, Database)
    return database


@pytest.fixture
def runs(guest_artefacts: Path) -> dict[str, Path]:
    return find_runs(guest_artefacts)


def run_folder(runs: dict[str, Path], kind: str) -> Path:
    if kind not in runs:
        pytest.fail(f"no {kind} run in the artefacts (runs found: {sorted(runs)})", pytrace=False)
    return runs[kind]


def read_mcap(folder: Path) -> tuple[Summary | None, dict[str, dict[str, str]]]:
    logs = sorted(folder.glob("*.mcap"))
    assert len(logs) == 1, f"expected one MCAP in {folder}, found {logs}"
    with logs[0].open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return summary, metadata


def topic_counts(summary: Summary) -> dict[str, int]:
    assert summary.statistics is not None
    return {
        summary.channels[channel_id].topic: count
        for channel_id, count in summary.statistics.channel_message_counts.items()
    }


def test_every_captured_frame_decodes_against_the_dbc_with_good_e2e_crcs(
    guest_artefacts: Path, runs: dict[str, Path], dbc: Database
) -> None:
    for kind in (KIND_TRACKING, KIND_SIGKILL, KIND_EMULATOR_STOP):
        run_folder(runs, kind)
    for folder in runs.values():
        capture = folder / CAPTURE
        report = decode_capture(read_candump_log(capture), dbc, e2e_ids(NODE_IDS))
        assert not report.problems, f"{capture}: {len(report.problems)} problems:\n" + "\n".join(
            report.problems[:20]
        )
        # The cycle's frames, both drivers' and the emulator's, are all there.
        for name in ("SYNC", "TORQUE", "ENCODER_1", "ENCODER_2", "HEARTBEAT_1", "HEARTBEAT_2"):
            assert report.frames_by_message.get(name, 0) > 0, (capture, report.frames_by_message)


def test_tracking_run_log_is_complete_and_ends_done(runs: dict[str, Path]) -> None:
    folder = run_folder(runs, KIND_TRACKING)
    summary, metadata = read_mcap(folder)
    assert summary is not None and summary.statistics is not None, "MCAP has no summary section"
    assert "afsmc.summary" in metadata, sorted(metadata)
    assert metadata["afsmc.summary"]["state"] == "DONE", metadata["afsmc.summary"]
    timing = json.loads(metadata["afsmc.summary"]["timing"])
    # At least half the cycles of the time in RUNNING: the emulated CPU overruns some.
    assert timing["cycles"] > 0.5 * TRACKING_RUNNING_S * RATE_HZ, timing
    counts = topic_counts(summary)
    # The emulator's TRUE_POSE frames reached the log: the metrics are on the true pose.
    assert counts.get(TOPIC_POSE_TRUE, 0) > 0.5 * timing["cycles"], counts


def test_afsmc_tracked_the_paper_circle_over_vcan0(runs: dict[str, Path]) -> None:
    folder = run_folder(runs, KIND_TRACKING)
    _summary, metadata = read_mcap(folder)
    metrics = json.loads(metadata["afsmc.summary"]["metrics"])
    # The error starts at 112 mm. On the host at this rate it settles into 5 mm in 1.05 s and
    # stays within 2.9 mm; in the guest it reached about 5 mm in 2 s, and overruns threw it back
    # to 30 mm for a moment (steady RMSE 11 mm). So the bounds are loose, stated as the band of
    # vcan_daemon_runs.SETTLE_BAND_M (50 mm): entered during the run and never left after it, and a
    # steady RMSE within 20 mm.
    assert metrics["settle_time_s"] is not None, metrics
    assert metrics["settle_time_s"] < TRACKING_RUNNING_S, metrics
    assert metrics["steady_max_error_m"] is not None, metrics
    assert metrics["steady_max_error_m"] < SETTLE_BAND_M, metrics
    assert metrics["steady_rmse_m"] < 0.02, metrics


def test_sigkill_faults_both_drivers_within_watchdog_plus_one_heartbeat_period(
    guest_artefacts: Path, runs: dict[str, Path], dbc: Database
) -> None:
    folder = run_folder(runs, KIND_SIGKILL)
    last_torque_s, faults = watchdog_faults(read_candump_log(folder / CAPTURE), dbc, NODE_IDS)
    record = RunRecord.read(folder)
    (guest_artefacts / WATCHDOG_REPORT).write_text(
        json.dumps(
            {
                "driver_watchdog_ms": DRIVER_WATCHDOG_MS,
                "heartbeat_period_s": HEARTBEAT_PERIOD_S,
                "sigkill_to_last_torque_s": None
                if record.signal_sent_s is None
                else last_torque_s - record.signal_sent_s,
                "drivers": [asdict(fault) for fault in faults],
            },
            indent=2,
        )
        + "\n"
    )
    limit_s = DRIVER_WATCHDOG_MS / 1000 + HEARTBEAT_PERIOD_S
    for fault in faults:
        assert fault.fault_frame_s is not None, f"node {fault.node_id} sent no FAULT frame"
        assert fault.fault_code == WATCHDOG_CODE, fault
        assert fault.fault_frame_s <= limit_s, (
            f"node {fault.node_id} faulted {fault.fault_frame_s * 1000:.1f} ms after the last "
            f"TORQUE frame, over the watchdog's {DRIVER_WATCHDOG_MS} ms plus one heartbeat period"
        )
        assert fault.heartbeat_fault_s is not None, f"node {fault.node_id}: no HEARTBEAT in FAULT"
        assert fault.heartbeat_fault_s <= limit_s, fault


def test_emulator_stop_run_log_ends_in_fault(runs: dict[str, Path]) -> None:
    folder = run_folder(runs, KIND_EMULATOR_STOP)
    record = RunRecord.read(folder)
    assert record.daemon_exit_code == 1, record
    summary, metadata = read_mcap(folder)
    assert summary is not None, "MCAP has no summary section"
    assert metadata["afsmc.summary"]["state"] == "FAULT", metadata["afsmc.summary"]

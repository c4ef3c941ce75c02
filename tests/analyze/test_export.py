from __future__ import annotations

import csv
import math
import tracemalloc
from pathlib import Path
from typing import Any

import can
import cantools
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from afsmc_hil.runlog import CanRecord
from firmware_protocol import DBC_PATH, Frame, encoder_checker
from tests.helpers.analyze_cli import analyze
from tests.helpers.mcap_messages import messages_by_topic
from tests.helpers.synthetic_logs import PERIOD_NS, write_log


def _messages(path: Path, topic: str) -> list[tuple[int, dict[str, Any]]]:
    return messages_by_topic(path, [topic]).get(topic, [])


def test_csv_export_values_equal_the_logged_ones(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    log = Path(short_afsmc["log"])
    code, _, _ = analyze("export", str(log), "--csv", str(tmp_path))
    assert code == 0
    with (tmp_path / "afsmc_controller.csv").open() as f:
        rows = list(csv.DictReader(f))
    logged = _messages(log, "/afsmc/controller")
    assert len(rows) == len(logged)
    for row, (t_ns, message) in zip(rows, logged, strict=True):
        assert int(row["log_time_ns"]) == t_ns
        assert int(row["timestamp.sec"]) == message["timestamp"]["sec"]
        assert int(row["timestamp.nanosec"]) == message["timestamp"]["nanosec"]
        for key, value in message.items():
            if key == "timestamp":
                continue
            if math.isnan(value):
                assert row[key] == ""
            else:
                assert float(row[key]) == value, key
    with (tmp_path / "afsmc_can_rx.csv").open() as f:
        frames = list(csv.DictReader(f))
    logged_rx = _messages(log, "/afsmc/can/rx")
    assert [(int(r["id"]), r["data"]) for r in frames] == [
        (m["id"], m["data"][: m["dlc"]].hex()) for _, m in logged_rx
    ]
    assert {p.name for p in tmp_path.iterdir()} >= {"afsmc_timing.csv", "afsmc_pose_true.csv"}


def test_candump_export_decodes_with_cantools_and_passes_the_e2e_check(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    dump = tmp_path / "run.log"
    code, _, _ = analyze("export", short_afsmc["log"], "--candump", str(dump))
    assert code == 0
    db = cantools.database.load_file(str(DBC_PATH))
    assert isinstance(db, cantools.database.can.Database)
    known = {m.frame_id for m in db.messages}
    checkers = {c.arbitration_id: c for c in (encoder_checker(1), encoder_checker(2))}
    lines = dump.read_text().splitlines()
    assert len(lines) > 1000
    for line in lines:
        stamp, interface, frame, direction = line.split()
        assert stamp.startswith("(") and interface == "can0" and direction in ("R", "T")
        ident_hex, data_hex = frame.split("#")
        ident, data = int(ident_hex, 16), bytes.fromhex(data_hex)
        assert ident in known, line
        db.decode_message(ident, data)
        if ident in checkers:
            checkers[ident].accept(Frame(ident, data))
    for checker in checkers.values():
        assert checker.counts.crc == 0 and checker.counts.accepted > 0


def _logged_frames(path: Path) -> list[tuple[int, bool, int, bytes]]:
    """Both CAN channels' frames as the mcap library reads them: log time order, frames of the
    same time in the order they were written (log time, received, id, payload)."""
    ros2 = DecoderFactory()
    frames = []
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(
            topics=["/afsmc/can/rx", "/afsmc/can/tx"], log_time_order=True
        ):
            decoder = ros2.decoder_for(channel.message_encoding, schema)
            assert decoder is not None
            frame = decoder(message.data)
            received = channel.topic == "/afsmc/can/rx"
            frames.append((message.log_time, received, frame.id, bytes(frame.data[: frame.dlc])))
    return frames


def _dumped_and_logged(
    log: str, tmp_path: Path
) -> tuple[list[tuple[int, bool, int, bytes]], list[can.Message]]:
    """The log's frames as the mcap library reads them, and its candump export read back by
    python-can."""
    dump = tmp_path / "run.log"
    code, _, _ = analyze("export", log, "--candump", str(dump))
    assert code == 0
    return _logged_frames(Path(log)), list(can.LogReader(dump))


def test_candump_export_reads_back_with_python_can_frame_for_frame_in_bus_order(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    # In lockstep a cycle's SYNC, the ENCODER replies and the TORQUE share one log time: the
    # dump keeps them in the order they went over the bus.
    logged, read = _dumped_and_logged(short_afsmc["log"], tmp_path)
    assert len(read) == len(logged)
    assert [(m.arbitration_id, bytes(m.data)) for m in read] == [
        (ident, data) for _, _, ident, data in logged
    ]
    assert [round(m.timestamp * 1e6) for m in read] == [t // 1000 for t, *_ in logged]
    assert {m.channel for m in read} == {"can0"}


def test_candump_export_says_which_frames_the_daemon_sent_and_which_it_received(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    logged, read = _dumped_and_logged(short_afsmc["log"], tmp_path)
    assert [(m.is_rx, m.arbitration_id) for m in read] == [
        (received, ident) for _, received, ident, _ in logged
    ]
    sent = {m.arbitration_id for m in read if not m.is_rx}
    assert {0x001, 0x002} <= sent  # SYNC and TORQUE
    assert {0x041, 0x042} <= {m.arbitration_id for m in read if m.is_rx}  # ENCODER


def test_candump_export_does_not_hold_the_whole_dump_in_memory(tmp_path: Path) -> None:
    # An hour at 1 kHz is 18 million frames: as one Python string per line, gathered before
    # the first was written, that took about 7 GB. Reading the log takes about 100 bytes a frame.
    frames = 20_000
    log = write_log(
        tmp_path / "frames.mcap",
        range(10),
        frames=(
            CanRecord(k // 5 * PERIOD_NS, k % 5 < 2, 0x41 + k % 5, bytes([k % 256]) * 8)
            for k in range(frames)
        ),
    )
    tracemalloc.start()
    try:
        code, _, _ = analyze("export", str(log), "--candump", str(tmp_path / "run.log"))
        _, peak_bytes = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert code == 0
    assert len((tmp_path / "run.log").read_text().splitlines()) == frames
    assert peak_bytes < 250 * frames

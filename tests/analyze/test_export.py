from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import cantools

from firmware_protocol import DBC_PATH, Frame, encoder_checker
from tests.analyze.conftest import analyze
from tests.mcap_messages import messages_by_topic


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
        stamp, interface, frame = line.split()
        assert stamp.startswith("(") and interface == "can0"
        ident_hex, data_hex = frame.split("#")
        ident, data = int(ident_hex, 16), bytes.fromhex(data_hex)
        assert ident in known, line
        db.decode_message(ident, data)
        if ident in checkers:
            checkers[ident].accept(Frame(ident, data))
    for checker in checkers.values():
        assert checker.counts.crc == 0 and checker.counts.accepted > 0

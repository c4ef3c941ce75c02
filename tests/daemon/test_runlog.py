"""The run log: topics, schemas and metadata; the writer process; drops; crash recovery."""

from __future__ import annotations

import json
import math
import os
import signal
import time
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from afsmc_hil.log_sink import InlineLogSink, ProcessLogSink
from afsmc_hil.runlog import (
    TOPIC_CAN_TX,
    TOPIC_CONTROLLER,
    TOPIC_LOG,
    TOPIC_POSE_ESTIMATED,
    TOPIC_POSE_TRUE,
    TOPIC_TIMING,
    CanRecord,
    CycleRecord,
    LogLevel,
    LogOptions,
    LogRecord,
    RunLogWriter,
    TruePoseRecord,
)

PERIOD_NS = 5_000_000
OFFSET_NS = 1_700_000_000_000_000_000
RUN_INFO = {"controller": "afsmc", "scenario": "paper-circle", "rate_hz": "200"}
CONFIG = {"loop": {"rate_hz": 200}}


def _cycle(k: int) -> CycleRecord:
    t = k * PERIOD_NS / 1e9
    return CycleRecord(
        cycle=k,
        t_s=t,
        deadline_ns=k * PERIOD_NS,
        lateness_ns=1000 + k,
        compute_ns=20_000,
        overrun=False,
        encoder_missed=0,
        x_m=0.2,
        y_m=0.1 + t,
        theta_rad=0.5,
        v_m_s=0.0,
        w_rad_s=0.0,
        ref_x_m=0.15,
        ref_y_m=0.0,
        ref_theta_rad=math.pi / 2,
        ref_v_m_s=0.075,
        ref_w_rad_s=0.5,
        torque_right_nm=0.01,
        torque_left_nm=-0.01,
        internals=(1.0, float("nan")),
    )


def _writer(path: Path, **kw: object) -> RunLogWriter:
    return RunLogWriter(
        path,
        epoch_offset_ns=OFFSET_NS,
        run_info=RUN_INFO,
        config=CONFIG,
        internal_names=("s_x", "s_y"),
        **kw,  # type: ignore[arg-type]
    )


def _messages_by_topic(path: Path) -> dict[str, list[dict[str, object]]]:
    out: dict[str, list[dict[str, object]]] = {}
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def test_inline_log_has_every_topic_with_foxglove_schemas(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = InlineLogSink(_writer(path))
    for k in range(10):
        sink.put(_cycle(k))
    sink.put(TruePoseRecord(0, 0.2, 0.1, 0.0))
    sink.put(CanRecord(0, True, 0x080, b"\x01"))
    sink.put(LogRecord(0, LogLevel.INFO, "state", "RUNNING"))
    sink.close({"state": "DONE"})

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.name: s.encoding for s in summary.schemas.values()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert schemas["foxglove.PoseInFrame"] == "jsonschema"
    assert schemas["foxglove.Log"] == "jsonschema"
    assert metadata["afsmc.run"]["controller"] == "afsmc"
    assert json.loads(metadata["afsmc.config"]["json"]) == CONFIG
    assert metadata["afsmc.summary"] == {"state": "DONE"}

    topics = _messages_by_topic(path)
    assert len(topics[TOPIC_POSE_ESTIMATED]) == 10
    pose = topics[TOPIC_POSE_ESTIMATED][2]
    assert pose["frame_id"] == "odom"
    quat = pose["pose"]["orientation"]  # type: ignore[index]
    assert math.isclose(2 * math.atan2(quat["z"], quat["w"]), 0.5)
    ctrl = topics[TOPIC_CONTROLLER][0]
    assert ctrl["s_x"] == 1.0 and ctrl["s_y"] is None  # NaN is logged as null, not lost
    assert topics[TOPIC_TIMING][3]["lateness_us"] == pytest.approx(1.003)
    assert topics[TOPIC_CAN_TX][0] == {
        "timestamp": {"sec": 1_700_000_000, "nsec": 0},
        "id": 0x080,
        "dlc": 1,
        "data": "01",
    }
    assert topics[TOPIC_LOG][0]["message"] == "RUNNING"
    assert len(topics[TOPIC_POSE_TRUE]) == 1


def test_process_sink_writes_a_complete_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(
        path,
        epoch_offset_ns=OFFSET_NS,
        run_info=RUN_INFO,
        config=CONFIG,
        internal_names=("s_x", "s_y"),
    )
    for k in range(500):
        assert sink.put(_cycle(k))
    sink.put(LogRecord(0, LogLevel.ERROR, "fault", "x" * 100_000))  # clipped, not dropped
    sink.close({"state": "DONE"})
    assert sink.drops == 0
    topics = _messages_by_topic(path)
    assert [m["cycle"] for m in topics[TOPIC_TIMING]] == list(range(500))
    assert str(topics[TOPIC_LOG][0]["message"]).endswith("[cut]")


def test_full_queue_drops_and_counts_instead_of_blocking(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(
        path, epoch_offset_ns=0, run_info=RUN_INFO, config=CONFIG, internal_names=("s_x", "s_y")
    )
    pid = sink._proc.pid
    time.sleep(0.5)  # let the child read its header before it is frozen
    os.kill(pid, signal.SIGSTOP)  # a writer stuck on the disk
    try:
        start = time.monotonic()
        results = [sink.put(_cycle(k)) for k in range(20_000)]
        elapsed = time.monotonic() - start
    finally:
        os.kill(pid, signal.SIGCONT)
    sink.close()
    assert not all(results)
    assert sink.drops == results.count(False) > 0
    assert elapsed < 5.0  # nothing waited for the frozen writer
    cycles = [int(m["cycle"]) for m in _messages_by_topic(path)[TOPIC_TIMING]]  # type: ignore[call-overload]
    assert cycles == sorted(cycles) and len(cycles) == 20_000 - sink.drops


def test_writer_finishes_the_file_when_the_daemon_vanishes(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(
        path, epoch_offset_ns=0, run_info=RUN_INFO, config=CONFIG, internal_names=("s_x", "s_y")
    )
    for k in range(100):
        sink.put(_cycle(k))
    sink._pipe.close()  # what the kernel does when the daemon is killed
    assert sink._proc.wait(timeout=30) == 0
    with path.open("rb") as f:
        reader = make_reader(f)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert "vanished" in metadata["afsmc.summary"]["ended"]
    assert len(_messages_by_topic(path)[TOPIC_TIMING]) == 100


def test_a_file_killed_mid_run_keeps_its_completed_chunks(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    # flush every 0.25 s of log time: 2 s of 200 Hz cycles make about 8 completed chunks
    writer = _writer(path, options=LogOptions(flush_interval_s=0.25))
    for k in range(400):
        writer.write_cycle(_cycle(k))
    cut = path.read_bytes()  # the file as a SIGKILL would leave it: no summary, no footer
    truncated = tmp_path / "cut.mcap"
    truncated.write_bytes(cut)
    writer.close()

    cycles: list[int] = []
    topics: dict[int, str] = {}
    with truncated.open("rb") as f, pytest.raises((McapError, EOFError)):
        for record in StreamReader(f, skip_magic=False).records:
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message) and topics[record.channel_id] == TOPIC_TIMING:
                cycles.append(json.loads(record.data)["cycle"])
    assert len(cycles) >= 300  # at most one flush interval (50 cycles) and change is lost
    assert cycles == list(range(len(cycles)))

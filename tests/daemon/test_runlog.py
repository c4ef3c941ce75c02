"""The run log: topics, schemas and metadata; the writer process; drops; crash recovery."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.runlog import (
    CONTROLLER_FIELDS,
    TIMING_MESSAGE,
    TOPIC_CAN_RX,
    TOPIC_CAN_TX,
    TOPIC_CONTROLLER,
    TOPIC_LOG,
    TOPIC_POSE_ESTIMATED,
    TOPIC_POSE_REFERENCE,
    TOPIC_POSE_TRUE,
    TOPIC_SCENE,
    TOPIC_TF,
    TOPIC_TIMING,
    CanRecord,
    CycleRecord,
    LogLevel,
    LogOptions,
    LogRecord,
    Record,
    RunLogWriter,
    TruePoseRecord,
)
from afsmc_hil.runlog.sink import InlineLogSink, LogSinkError, ProcessLogSink
from firmware_protocol import SYNC_ID, TORQUE_ID, TRUE_POSE_ID, encoder_id
from tests.helpers.mcap_messages import messages_by_topic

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
        send_ns=7_000,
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
        true_x_m=0.2 + 1e-6,
        true_y_m=math.nan,
        true_theta_rad=0.5,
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


def _messages_by_topic(path: Path) -> dict[str, list[dict[str, Any]]]:
    return {t: [m for _, m in ms] for t, ms in messages_by_topic(path).items()}


def test_the_cycle_record_fields_are_the_controller_channel_fields_in_order() -> None:
    # The writer packs the record's fields 8 to 22, x_m to true_theta_rad, as CONTROLLER_FIELDS.
    fields = CycleRecord._fields
    assert fields[8:23] == CONTROLLER_FIELDS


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
        encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert schemas["foxglove.PoseInFrame"] == "jsonschema"
    assert schemas["foxglove.Log"] == "jsonschema"
    assert schemas["afsmc_msgs/msg/ControllerState"] == "ros2msg"
    assert encodings[TOPIC_POSE_ESTIMATED] == encodings[TOPIC_LOG] == "json"
    assert encodings[TOPIC_CONTROLLER] == encodings[TOPIC_CAN_TX] == "cdr"
    assert metadata["afsmc.run"]["controller"] == "afsmc"
    assert json.loads(metadata["afsmc.config"]["json"]) == CONFIG
    assert metadata["afsmc.summary"] == {"state": "DONE"}

    topics = _messages_by_topic(path)
    assert len(topics[TOPIC_POSE_ESTIMATED]) == 10
    pose = topics[TOPIC_POSE_ESTIMATED][2]
    assert pose["frame_id"] == "odom"
    quat = pose["pose"]["orientation"]
    assert math.isclose(2 * math.atan2(quat["z"], quat["w"]), 0.5)
    ctrl = topics[TOPIC_CONTROLLER][2]
    assert ctrl["timestamp"] == {"sec": 1_700_000_000, "nanosec": 2 * PERIOD_NS}
    assert ctrl["cycle"] == 2 and ctrl["t_s"] == 0.01 and ctrl["y_m"] == 0.1 + 0.01
    assert ctrl["true_x_m"] == 0.2 + 1e-6 and math.isnan(ctrl["true_y_m"])
    assert ctrl["s_x"] == 1.0 and math.isnan(ctrl["s_y"])  # NaN is kept as NaN
    timing = topics[TOPIC_TIMING][3]
    assert timing["lateness_us"] == pytest.approx(1.003)
    assert (timing["compute_us"], timing["send_us"]) == (20.0, 7.0)  # the sends: of compute
    assert timing["deadline_ns"] == 3 * PERIOD_NS and timing["overrun"] is False
    assert topics[TOPIC_CAN_TX][0] == {
        "timestamp": {"sec": 1_700_000_000, "nanosec": 0},
        "id": 0x080,
        "dlc": 1,
        "data": b"\x01" + bytes(7),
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


def test_a_batch_longer_than_one_atomic_write_goes_in_parts_and_nothing_is_dropped(
    tmp_path: Path,
) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(
        path, epoch_offset_ns=0, run_info=RUN_INFO, config=CONFIG, internal_names=("s_x",)
    )
    frames: list[Record] = [CanRecord(k * 1000, False, 0x701, bytes(8)) for k in range(1000)]
    assert sink.put_batch(frames)
    sink.close({"state": "DONE"})
    assert sink.drops == 0
    assert len(messages_by_topic(path)[TOPIC_CAN_RX]) == 1000


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_the_writer_process_keeps_off_the_loops_cpus_where_there_are_others(
    tmp_path: Path,
) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(
        path, epoch_offset_ns=0, run_info=RUN_INFO, config=CONFIG, internal_names=("s_x", "s_y")
    )
    allowed = os.sched_getaffinity(0)
    loop_cpu = min(allowed)
    try:
        assert sink.keep_off_cpus(allowed) is None  # no CPU left to go to: left as it is
        assert os.sched_getaffinity(sink._proc.pid) == allowed
        assert sink.keep_off_cpus({loop_cpu}) is None
        threads = [int(t) for t in os.listdir(f"/proc/{sink._proc.pid}/task")]
        assert [os.sched_getaffinity(t) for t in threads] == [allowed - {loop_cpu}] * len(threads)
        assert sink.put(_cycle(0))
    finally:
        sink.close({"state": "DONE"})
    assert len(messages_by_topic(path)[TOPIC_CONTROLLER]) == 1


def test_a_writer_that_cannot_open_its_file_is_an_error_at_start(tmp_path: Path) -> None:
    path = tmp_path / "no-such-directory" / "run.mcap"
    with pytest.raises(LogSinkError, match=r"cannot start the log writer for .*exited with code"):
        ProcessLogSink(
            path, epoch_offset_ns=0, run_info=RUN_INFO, config=CONFIG, internal_names=("s_x",)
        )


@pytest.mark.wallclock
def test_full_queue_drops_and_counts_instead_of_blocking(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(
        path, epoch_offset_ns=0, run_info=RUN_INFO, config=CONFIG, internal_names=("s_x", "s_y")
    )
    pid = sink._proc.pid
    os.kill(pid, signal.SIGSTOP)  # a writer stuck on the disk (its file is open already)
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
    cycles = [int(m["cycle"]) for m in _messages_by_topic(path)[TOPIC_TIMING]]
    assert cycles == sorted(cycles) and len(cycles) == 20_000 - sink.drops


@pytest.mark.wallclock
def test_closing_with_the_queue_full_and_the_writer_stuck_gives_up_after_its_timeout(
    tmp_path: Path,
) -> None:
    """A writer stuck on a hung disk: the end of the run waits for it no longer than the close's
    timeout, also when the close record finds no room in the pipe."""
    path = tmp_path / "run.mcap"
    sink = ProcessLogSink(
        path, epoch_offset_ns=0, run_info=RUN_INFO, config=CONFIG, internal_names=("s_x", "s_y")
    )
    pid = sink._proc.pid
    os.kill(pid, signal.SIGSTOP)
    # Were the close to wait for room in the pipe, this lets it go on (and the test fail).
    rescue = threading.Timer(60.0, os.kill, (pid, signal.SIGCONT))
    rescue.start()
    try:
        k = 0
        while sink.put(_cycle(k)):  # until the pipe is full
            k += 1
        with pytest.raises(LogSinkError, match=r"did not finish within 1 s; .*run\.mcap holds"):
            sink.close({"state": "DONE"}, timeout_s=1.0)
    finally:
        rescue.cancel()
        rescue.join()  # its thread ends on its own time: a loaded machine had it outlive the test
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)
    assert sink._proc.wait(timeout=30) == -signal.SIGKILL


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
                cycles.append(TIMING_MESSAGE.decode(record.data)["cycle"])
    assert len(cycles) >= 300  # at most one flush interval (50 cycles) and change is lost
    assert cycles == list(range(len(cycles)))


def test_poses_are_written_in_chunks_of_their_own(tmp_path: Path) -> None:
    # A reader that needs no poses (the analyser) skips their chunks undecompressed.
    path = tmp_path / "run.mcap"
    writer = _writer(path, options=LogOptions(flush_interval_s=0.1))
    for k in range(200):
        writer.write(TruePoseRecord(k * PERIOD_NS, 0.2, 0.1, 0.0))
        writer.write(CanRecord(k * PERIOD_NS, True, 0x080, bytes([k & 0xFF])))
        writer.write_cycle(_cycle(k))
    writer.close()
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    topic = {c.id: c.topic for c in summary.channels.values()}
    poses = {TOPIC_POSE_ESTIMATED, TOPIC_POSE_REFERENCE, TOPIC_POSE_TRUE, TOPIC_TF, TOPIC_SCENE}
    kinds = [
        {topic[ch] in poses for ch in chunk.message_index_offsets}
        for chunk in summary.chunk_indexes
        if chunk.message_index_offsets
    ]
    assert len(kinds) >= 10 and all(len(kind) == 1 for kind in kinds)
    assert {True} in kinds and {False} in kinds
    counts = {topic[ch]: n for ch, n in summary.statistics.channel_message_counts.items()}
    assert counts[TOPIC_POSE_TRUE] == counts[TOPIC_TIMING] == counts[TOPIC_CAN_TX] == 200


def _shape(schema: dict[str, Any]) -> Any:
    """A JSON Schema reduced to what a reader decodes by: titles, types, bounds, property names
    and nesting, enum values (descriptions left out)."""
    out: dict[str, Any] = {
        key: schema[key] for key in ("title", "type", "minimum", "maximum") if key in schema
    }
    if "properties" in schema:
        out["properties"] = {name: _shape(sub) for name, sub in schema["properties"].items()}
    if "oneOf" in schema:
        out["oneOf"] = [(option["title"], option["const"]) for option in schema["oneOf"]]
    return out


_TIME = {
    "title": "time",
    "type": "object",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}
# Foxglove's published JSON Schemas (foxglove/schemas, schemas/jsonschema/), in that shape.
FOXGLOVE_POSE_IN_FRAME = {
    "title": "foxglove.PoseInFrame",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": {
            "title": "foxglove.Pose",
            "type": "object",
            "properties": {
                "position": {
                    "title": "foxglove.Vector3",
                    "type": "object",
                    "properties": {k: {"type": "number"} for k in "xyz"},
                },
                "orientation": {
                    "title": "foxglove.Quaternion",
                    "type": "object",
                    "properties": {k: {"type": "number"} for k in "xyzw"},
                },
            },
        },
    },
}
FOXGLOVE_LOG = {
    "title": "foxglove.Log",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {
            "title": "foxglove.LogLevel",
            "oneOf": [
                ("UNKNOWN", 0),
                ("DEBUG", 1),
                ("INFO", 2),
                ("WARNING", 3),
                ("ERROR", 4),
                ("FATAL", 5),
            ],
        },
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}


def _conforms(value: Any, shape: dict[str, Any]) -> bool:
    """Whether a decoded JSON message has exactly the fields of `shape`, of its types."""
    if "oneOf" in shape:
        return value in [const for _, const in shape["oneOf"]]
    kind = shape.get("type")
    if kind == "object":
        props = shape["properties"]
        return (
            isinstance(value, dict)
            and value.keys() == props.keys()
            and all(_conforms(value[k], props[k]) for k in props)
        )
    if kind == "integer":
        ok = isinstance(value, int) and not isinstance(value, bool)
        return ok and shape.get("minimum", value) <= value <= shape.get("maximum", value)
    if kind == "number":
        return isinstance(value, int | float) and not isinstance(value, bool)
    return kind == "string" and isinstance(value, str)


def test_the_pose_and_log_schemas_are_foxgloves_field_for_field(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    writer = _writer(path)
    for k in range(3):
        writer.write_cycle(_cycle(k))
    writer.write(TruePoseRecord(0, 0.2, 0.1, -3.0))
    for level in LogLevel:
        writer.write(LogRecord(0, level, "state", f"a line at {level.name}"))
    writer.close()
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    schemas = {
        s.name: json.loads(s.data) for s in summary.schemas.values() if s.encoding == "jsonschema"
    }
    assert _shape(schemas["foxglove.PoseInFrame"]) == FOXGLOVE_POSE_IN_FRAME
    assert _shape(schemas["foxglove.Log"]) == FOXGLOVE_LOG

    topics = messages_by_topic(path)
    poses = [
        m for t in (TOPIC_POSE_ESTIMATED, TOPIC_POSE_REFERENCE, TOPIC_POSE_TRUE) for m in topics[t]
    ]
    assert len(poses) == 7
    for log_time, pose in poses:
        assert _conforms(pose, FOXGLOVE_POSE_IN_FRAME), pose
        stamp = pose["timestamp"]
        assert stamp["sec"] * 1_000_000_000 + stamp["nsec"] == log_time
    _, true_pose = topics[TOPIC_POSE_TRUE][0]
    q = true_pose["pose"]["orientation"]
    assert math.isclose(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2, 1.0)
    assert math.isclose(2 * math.atan2(q["z"], q["w"]), -3.0)
    lines = topics[TOPIC_LOG]
    assert [m["level"] for _, m in lines] == [1, 2, 3, 4, 5]  # DEBUG ... FATAL
    assert all(_conforms(m, FOXGLOVE_LOG) for _, m in lines)


README_TOPICS = {
    TOPIC_POSE_ESTIMATED: ("foxglove.PoseInFrame", "jsonschema", "json"),
    TOPIC_POSE_REFERENCE: ("foxglove.PoseInFrame", "jsonschema", "json"),
    TOPIC_POSE_TRUE: ("foxglove.PoseInFrame", "jsonschema", "json"),
    TOPIC_CONTROLLER: ("afsmc_msgs/msg/ControllerState", "ros2msg", "cdr"),
    TOPIC_TIMING: ("afsmc_msgs/msg/CycleTiming", "ros2msg", "cdr"),
    TOPIC_CAN_RX: ("afsmc_msgs/msg/CanFrame", "ros2msg", "cdr"),
    TOPIC_CAN_TX: ("afsmc_msgs/msg/CanFrame", "ros2msg", "cdr"),
    TOPIC_LOG: ("foxglove.Log", "jsonschema", "json"),
    TOPIC_TF: ("foxglove.FrameTransform", "jsonschema", "json"),
    TOPIC_SCENE: ("foxglove.SceneUpdate", "jsonschema", "json"),
}


def test_a_run_on_the_emulator_logs_what_the_readme_says_in_a_file_readers_that_check_accept(
    tmp_path: Path,
) -> None:
    config = config_for_scenario(
        "paper-circle", bus={"interface": "virtual"}, loop={"duration_s": 1}
    )
    run = run_on_emulator(config, log_dir=tmp_path)
    assert run.result.state is DaemonState.DONE and run.log_path is not None

    with run.log_path.open("rb") as f:  # every chunk's CRC checked, every record read
        records = list(StreamReader(f, skip_magic=False, validate_crcs=True).records)
    assert sum(isinstance(r, Message) for r in records) > 1000
    with run.log_path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        in_file_order = [
            (channel.topic, message.log_time)
            for _, channel, message in reader.iter_messages(log_time_order=False)
        ]
    topics = {
        c.topic: (
            summary.schemas[c.schema_id].name,
            summary.schemas[c.schema_id].encoding,
            c.message_encoding,
        )
        for c in summary.channels.values()
    }
    assert topics == README_TOPICS
    last: dict[str, int] = {}
    for topic, log_time in in_file_order:
        assert log_time >= last.get(topic, 0), topic
        last[topic] = log_time

    decoded = messages_by_topic(run.log_path)
    assert decoded.keys() == README_TOPICS.keys()  # none is empty
    for topic in (TOPIC_CONTROLLER, TOPIC_TIMING, TOPIC_CAN_RX, TOPIC_CAN_TX):
        for log_time, message in decoded[topic]:
            stamp = message["timestamp"]
            assert stamp["sec"] * 1_000_000_000 + stamp["nanosec"] == log_time
    cycles = [m["cycle"] for _, m in decoded[TOPIC_TIMING]]
    assert cycles == [m["cycle"] for _, m in decoded[TOPIC_CONTROLLER]]
    assert cycles == list(range(cycles[0], cycles[0] + len(cycles)))
    sent = {m["id"] for _, m in decoded[TOPIC_CAN_TX]}
    received = {m["id"] for _, m in decoded[TOPIC_CAN_RX]}
    assert {SYNC_ID, TORQUE_ID} <= sent
    assert {encoder_id(1), encoder_id(2), TRUE_POSE_ID} <= received

    assert json.loads(metadata["afsmc.config"]["json"]) == json.loads(json.dumps(config.document))
    assert metadata["afsmc.run"]["clock"] == "lockstep"
    assert metadata["afsmc.summary"]["state"] == "DONE"

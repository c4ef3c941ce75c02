"""Logs with the afsmc-hil profile that another writer made or filtered: a channel short of the
fields the figures need is refused in one line naming it, not a traceback, and a channel left
out gives no figures rather than zeros."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import Writer

from afsmc_hil.runlog import (
    PROFILE,
    TIMING_MESSAGE,
    TOPIC_CAN_RX,
    TOPIC_CONTROLLER,
    TOPIC_TIMING,
    CanRecord,
)
from afsmc_hil.runlog.cdr import TIME_TYPE, Field, FixedMessage
from firmware_protocol import e2e, encoder_id
from tests.helpers.analyze_cli import analyze
from tests.helpers.synthetic_logs import write_log

PERIOD_NS = 5_000_000


def _write(path: Path, channels: dict[str, tuple[FixedMessage, list[tuple[object, ...]]]]) -> Path:
    """An afsmc-hil-profile MCAP file with the given CDR channels and their messages."""
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start(profile=PROFILE, library="another writer")
        for topic, (message, rows) in channels.items():
            schema = writer.register_schema(message.name, "ros2msg", message.schema_text().encode())
            channel = writer.register_channel(topic, "cdr", schema)
            for k, row in enumerate(rows):
                t_ns = k * PERIOD_NS
                writer.add_message(channel, t_ns, message.pack(*row), t_ns)
        writer.add_metadata("afsmc.run", {"controller": "afsmc", "rate_hz": "200"})
        writer.finish()  # type: ignore[no-untyped-call]
    return path


def test_a_controller_channel_without_the_pose_and_torque_fields_is_refused_naming_them(
    tmp_path: Path,
) -> None:
    message = FixedMessage(
        "afsmc_msgs/msg/ControllerState",
        [Field("timestamp", TIME_TYPE), Field("cycle", "uint64"), Field("t_s", "float64")],
    )
    path = _write(
        tmp_path / "other.mcap",
        {TOPIC_CONTROLLER: (message, [(0, k, k, k * 0.005) for k in range(5)])},
    )
    for command in (
        ["report", str(path), "--out", str(tmp_path / "r")],
        ["check", str(path), "--max-settle-s", "2"],
    ):
        code, _, err = analyze(*command)
        assert code == 2 and err.count("\n") == 1, err
        assert f"{path}: {TOPIC_CONTROLLER} has no field x_m, y_m, theta_rad" in err


def test_can_frames_without_a_payload_are_refused_naming_the_channel(tmp_path: Path) -> None:
    frames = FixedMessage(
        "afsmc_msgs/msg/CanFrame", [Field("timestamp", TIME_TYPE), Field("id", "uint32")]
    )
    path = _write(
        tmp_path / "other.mcap", {TOPIC_CAN_RX: (frames, [(0, k, 0x181) for k in range(3)])}
    )
    code, _, err = analyze("export", str(path), "--candump", str(tmp_path / "run.log"))
    assert code == 2 and err.count("\n") == 1, err
    assert f"{path}: {TOPIC_CAN_RX} has no id, dlc and data fields" in err


def test_a_log_without_its_timing_channel_has_no_loop_times_and_fails_their_bounds(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    # The run log filtered down to everything but /afsmc/timing, as `mcap filter` can.
    path = _rewrite(Path(short_afsmc["log"]), tmp_path / "filtered.mcap", skip_topic=TOPIC_TIMING)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nor a plotting library's warning about an empty plot
        code, out, err = analyze("report", str(path), "--out", str(tmp_path / "r"), "--json")
    assert code == 0 and err == "", err
    timing = json.loads(out)["timing"]
    assert timing["cycles"] == 0
    assert all(timing[key] is None for key in ("jitter_p99_us", "jitter_max_us", "compute_p50_us"))
    code, out, _ = analyze("check", str(path), "--max-jitter-us", "1000")
    assert code == 1 and out.splitlines() == ["FAIL jitter_max_us = none µs (bound <= 1000 µs)"]


def _rewrite(source: Path, path: Path, *, skip_topic: str = "", **writer_options: Any) -> Path:
    """`source`'s messages and metadata written again by the mcap library's Writer."""
    with source.open("rb") as src, path.open("wb") as dst:
        reader = make_reader(src)
        writer = Writer(dst, **writer_options)
        writer.start(profile=reader.get_header().profile, library="mcap")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic == skip_topic:
                continue
            if channel.id not in channels:
                assert schema is not None
                if schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id]
                )
            writer.add_message(
                channels[channel.id], message.log_time, message.data, message.publish_time
            )
        for metadata in reader.iter_metadata():
            writer.add_metadata(metadata.name, metadata.metadata)
        writer.finish()  # type: ignore[no-untyped-call]
    return path


def test_a_log_written_without_chunks_is_read_whole(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    path = _rewrite(Path(short_afsmc["log"]), tmp_path / "flat.mcap", use_chunking=False)
    code, out, err = analyze("report", str(path), "--out", str(tmp_path / "r"), "--json")
    assert code == 0, err
    record = json.loads(out)
    assert record["metrics"] == short_afsmc["metrics"]
    assert record["timing"]["cycles"] == short_afsmc["timing"]["cycles"]
    code, out, _ = analyze("info", str(path))
    counts = {line.split()[0]: line.split()[1] for line in out.splitlines() if "messages" in line}
    assert counts[TOPIC_CONTROLLER] == str(short_afsmc["timing"]["cycles"])


def test_crc_rejections_in_a_log_without_its_timing_channel_are_counted_per_second(
    tmp_path: Path,
) -> None:
    # An ENCODER frame of the left driver whose CRC byte is wrong, 0.5 s into a 2 s run.
    bad_frame = CanRecord(100 * PERIOD_NS, False, encoder_id(1), bytes(8))
    assert e2e.profile2_crc(encoder_id(1), bytes(8)) != 0
    run = write_log(tmp_path / "run.mcap", range(400), frames=[bad_frame])
    path = _rewrite(run, tmp_path / "filtered.mcap", skip_topic=TOPIC_TIMING)
    code, out, err = analyze("report", str(path), "--out", str(tmp_path / "r"), "--json")
    assert code == 0, err
    record = json.loads(out)
    assert record["frames"]["crc_rejections"] == record["timing"]["crc_errors"] == 1


def test_a_timing_channel_from_before_the_send_time_has_no_send_figures(tmp_path: Path) -> None:
    # /afsmc/timing as afsmc-hil wrote it before it logged the send time: no send_us field.
    older = FixedMessage(
        TIMING_MESSAGE.name, [f for f in TIMING_MESSAGE.fields if f.name != "send_us"]
    )
    run = write_log(tmp_path / "run.mcap", range(40), summary={})
    path = tmp_path / "older.mcap"
    with run.open("rb") as src, path.open("wb") as dst:
        reader = make_reader(src)
        writer = Writer(dst)
        writer.start(profile=PROFILE, library="afsmc-hil, earlier")
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            data, message_schema = message.data, (schema.name, schema.encoding, schema.data)
            if channel.topic == TOPIC_TIMING:
                row = TIMING_MESSAGE.decode(data)
                data = older.pack(*(row[c.name] for c in older.columns))
                message_schema = (older.name, "ros2msg", older.schema_text().encode())
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, writer.register_schema(*message_schema)
                )
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time)
        for metadata in reader.iter_metadata():
            writer.add_metadata(metadata.name, metadata.metadata)
        writer.finish()  # type: ignore[no-untyped-call]
    bounds = ("--max-compute-p99-us", "100", "--max-send-p99-us", "100", "--allow-fault")
    code, out, err = analyze("check", str(path), *bounds)
    assert code == 1, err
    assert out.splitlines()[-2:] == [
        "ok   compute_p99_us = 100 µs (bound <= 100 µs)",
        "FAIL send_p99_us = none µs (bound <= 100 µs)",
    ]
    code, out, err = analyze("check", str(run), *bounds)
    assert code == 0, err
    assert "ok   send_p99_us = 30 µs (bound <= 100 µs)" in out.splitlines()

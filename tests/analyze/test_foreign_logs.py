"""Logs with the afsmc-hil profile that another writer made: a channel short of the fields the
figures need is refused in one line naming it, not a traceback."""

from __future__ import annotations

from pathlib import Path

from mcap.writer import Writer

from afsmc_hil.cdr import TIME_TYPE, Field, FixedMessage
from afsmc_hil.runlog import PROFILE, TOPIC_CAN_RX, TOPIC_CONTROLLER
from tests.analyze.conftest import analyze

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

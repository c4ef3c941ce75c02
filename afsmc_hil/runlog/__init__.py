"""The run log: one MCAP file per run, written from records the control loop hands over.

Topics. The poses and the log lines are JSON with Foxglove's well-known JSON Schemas, so
Foxglove's 3D, plot and log panels open them without set-up; the per-cycle and per-frame
channels, many times more numerous, are fixed-size ROS 2 messages in CDR (`ros2msg` schemas,
see `afsmc_hil.runlog.cdr`), which Foxglove decodes as well and the analyser reads a chunk at a
time:

- `/afsmc/pose/estimated` (foxglove.PoseInFrame, JSON): odometry pose of the axle midpoint,
  frame `odom`;
- `/afsmc/pose/reference` (foxglove.PoseInFrame, JSON): the reference sampled at the deadline;
- `/afsmc/pose/true` (foxglove.PoseInFrame, JSON): the emulator's true pose, on the emulator
  only;
- `/afsmc/controller` (afsmc_msgs/msg/ControllerState, CDR): estimate, reference, true pose
  (NaN where none was received for the cycle), torques, the controller's internals;
- `/afsmc/timing` (afsmc_msgs/msg/CycleTiming, CDR): deadline, wake-up lateness, compute time
  and the part of it spent sending, overrun, misses;
- `/afsmc/can/rx`, `/afsmc/can/tx` (afsmc_msgs/msg/CanFrame, CDR): every raw CAN frame;
- `/afsmc/log` (foxglove.Log, JSON): daemon state changes, warnings and faults;
- `/afsmc/tf` (foxglove.FrameTransform, JSON): `odom` -> `base_link` (the estimate),
  `base_link_true` (the true pose) and `reference`, at `transform_rate_hz` of log time;
- `/afsmc/scene` (foxglove.SceneUpdate, JSON): the reference, driven and true paths as lines
  and the robot model on `base_link`, at `scene_rate_hz` (see `afsmc_hil.runlog.scene`).

Metadata records: `afsmc.run` (version, controller, scenario, rate, clock), `afsmc.config` (the
whole configuration as JSON) and, when the run ends in order, `afsmc.summary`.

Log times are nanoseconds since the Unix epoch: the loop's clock plus an offset fixed at start.
Messages are gathered for `flush_interval_s` of log time (or a chunk's worth of bytes) and then
written as two runs of chunks: the pose and 3D topics, then everything else. So a process killed
outright loses at most that much, a run that ends in order leaves a complete, indexed file (also
when the file or its folder was deleted during the run: it is written again at the end), and
a reader that needs no poses (the analyser) skips their chunks without decompressing them.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NamedTuple

from mcap.writer import CompressionType, Writer

from afsmc_hil import __version__
from afsmc_hil.runlog.cdr import TIME_TYPE, Field, FixedMessage
from afsmc_hil.runlog.scene import (
    FRAME_BASE,
    FRAME_ODOM,
    FRAME_REFERENCE,
    FRAME_TRANSFORM_SCHEMA,
    FRAME_TRUE,
    SCENE_UPDATE_SCHEMA,
    RobotShape,
    SceneFeed,
    frame_transform_json,
)

if TYPE_CHECKING:  # the live view's server library is loaded only for a live run
    from afsmc_hil.runlog.live import LiveView

PROFILE = "afsmc-hil"
TOPIC_POSE_ESTIMATED = "/afsmc/pose/estimated"
TOPIC_POSE_REFERENCE = "/afsmc/pose/reference"
TOPIC_POSE_TRUE = "/afsmc/pose/true"
TOPIC_CONTROLLER = "/afsmc/controller"
TOPIC_TIMING = "/afsmc/timing"
TOPIC_CAN_RX = "/afsmc/can/rx"
TOPIC_CAN_TX = "/afsmc/can/tx"
TOPIC_LOG = "/afsmc/log"
TOPIC_TF = "/afsmc/tf"
TOPIC_SCENE = "/afsmc/scene"
POSE_FRAME_ID = FRAME_ODOM
LIVE_HOST = "127.0.0.1"
"""The only address the live view listens on (`afsmc_hil.runlog.live`)."""
DEFAULT_LIVE_PORT = 8765
"""The live view's port unless told otherwise: Foxglove's own default."""


class LogLevel(IntEnum):
    """foxglove.Log levels."""

    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5


class CycleRecord(NamedTuple):
    """Everything one control cycle hands to the logger. Times are on the loop's clock."""

    cycle: int
    t_s: float  # time on the reference trajectory (0 at the first RUNNING cycle)
    deadline_ns: int
    lateness_ns: int  # wake-up time minus deadline
    compute_ns: int  # the cycle's own work: SYNC sent, ENCODERs in to TORQUE sent
    send_ns: int  # of compute_ns, the drives' two sending calls: SYNC (or requests), TORQUE
    overrun: bool  # the cycle ran past the next deadline
    encoder_missed: int  # drivers whose ENCODER was missing, late or rejected this cycle
    x_m: float
    y_m: float
    theta_rad: float
    v_m_s: float
    w_rad_s: float
    ref_x_m: float
    ref_y_m: float
    ref_theta_rad: float
    ref_v_m_s: float
    ref_w_rad_s: float
    torque_right_nm: float
    torque_left_nm: float
    true_x_m: float  # the emulator's true pose latched at this cycle's SYNC; NaN when none came
    true_y_m: float
    true_theta_rad: float
    internals: tuple[float, ...]  # values for the names given to `RunLogWriter.internal_names`


class TruePoseRecord(NamedTuple):
    t_ns: int
    x_m: float
    y_m: float
    theta_rad: float


class CanRecord(NamedTuple):
    t_ns: int
    tx: bool
    arbitration_id: int
    data: bytes


class LogRecord(NamedTuple):
    t_ns: int
    level: int
    name: str
    message: str


Record = CycleRecord | TruePoseRecord | CanRecord | LogRecord


def _time_schema() -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
    }


def _xyz_schema(title: str, keys: Sequence[str]) -> dict[str, Any]:
    return {
        "type": "object",
        "title": title,
        "properties": {key: {"type": "number"} for key in keys},
    }


POSE_IN_FRAME_SCHEMA: dict[str, Any] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _time_schema(),
        "frame_id": {"type": "string"},
        "pose": {
            "type": "object",
            "title": "foxglove.Pose",
            "properties": {
                "position": _xyz_schema("foxglove.Vector3", "xyz"),
                "orientation": _xyz_schema("foxglove.Quaternion", "xyzw"),
            },
        },
    },
}

LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _time_schema(),
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}

_CONTROLLER_UNITS = (
    ("x_m", "estimated pose (odometry), m"),
    ("y_m", "m"),
    ("theta_rad", "rad, unwrapped"),
    ("v_m_s", "estimated forward speed, m/s"),
    ("w_rad_s", "estimated turn rate, rad/s"),
    ("ref_x_m", "reference at the deadline, m"),
    ("ref_y_m", "m"),
    ("ref_theta_rad", "rad"),
    ("ref_v_m_s", "m/s"),
    ("ref_w_rad_s", "rad/s"),
    ("torque_right_nm", "wheel torque sent, N m"),
    ("torque_left_nm", "N m"),
    ("true_x_m", "emulator's true pose at this cycle's SYNC, m; NaN when none came"),
    ("true_y_m", "m"),
    ("true_theta_rad", "rad"),
)
CONTROLLER_FIELDS = tuple(name for name, _ in _CONTROLLER_UNITS)
"""The fixed number fields of /afsmc/controller after `cycle` and `t_s`, in order."""


def controller_message(internal_names: Sequence[str]) -> FixedMessage:
    """afsmc_msgs/msg/ControllerState: fixed fields plus the controller's own internals."""
    return FixedMessage(
        "afsmc_msgs/msg/ControllerState",
        [
            Field("timestamp", TIME_TYPE, "the cycle's deadline"),
            Field("cycle", "uint64"),
            Field("t_s", "float64", "time on the reference, 0 when RUNNING starts"),
            *(Field(name, "float64", comment) for name, comment in _CONTROLLER_UNITS),
            *(Field(name, "float64") for name in internal_names),
        ],
    )


TIMING_MESSAGE = FixedMessage(
    "afsmc_msgs/msg/CycleTiming",
    [
        Field("timestamp", TIME_TYPE, "the cycle's deadline"),
        Field("cycle", "uint64"),
        Field("deadline_ns", "int64", "deadline on the loop's clock"),
        Field("lateness_us", "float64", "wake-up time minus deadline"),
        Field(
            "compute_us",
            "float64",
            "the cycle's own work: sending SYNC, then from the ENCODERs in to TORQUE sent; "
            "wall-clock time on the wall clock, the thread's CPU time in lockstep",
        ),
        Field(
            "send_us",
            "float64",
            "of compute_us, the time in the drives' two sending calls (the cycle's SYNC or "
            "requests, then its torques): encoding and the link's writes",
        ),
        Field("overrun", "bool", "the cycle ran past the next deadline"),
        Field("encoder_missed", "uint8", "drivers whose ENCODER was missed this cycle"),
    ],
)

CAN_FRAME_MESSAGE = FixedMessage(
    "afsmc_msgs/msg/CanFrame",
    [
        Field("timestamp", TIME_TYPE, "when the daemon sent or received it"),
        Field("id", "uint32", "11-bit arbitration identifier"),
        Field("dlc", "uint8", "payload length, 0 to 8"),
        Field("data", "uint8[8]", "payload, zero-padded to 8 bytes"),
    ],
)


@dataclass(frozen=True, slots=True)
class LogOptions:
    """How the MCAP file is chunked, and how often the 3D scene is written (0: never)."""

    chunk_size_bytes: int = 256 * 1024
    flush_interval_s: float = 0.25
    transform_rate_hz: float = 100.0
    scene_rate_hz: float = 2.0


def _pose_json(t_ns: int, x: float, y: float, theta: float) -> bytes:
    """foxglove.PoseInFrame as JSON, written from a template (a pose per cycle on three topics
    makes json.dumps the writer's main cost). A non-finite value is written as null."""
    half = 0.5 * theta
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return (
        _POSE_TEMPLATE
        % (sec, nsec, _number(x), _number(y), _number(math.sin(half)), _number(math.cos(half)))
    ).encode()


_POSE_TEMPLATE = (
    '{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"' + POSE_FRAME_ID + '",'
    '"pose":{"position":{"x":%s,"y":%s,"z":0.0},'
    '"orientation":{"x":0.0,"y":0.0,"z":%s,"w":%s}}}'
)


def _number(value: float) -> str:
    # JSON has no NaN or infinity; a non-finite value is logged as null rather than lost.
    return repr(value) if math.isfinite(value) else "null"


class RunLogWriter:
    """Turns records into MCAP messages. Not thread-safe: one writer per thread or process."""

    def __init__(
        self,
        output: str | Path | IO[bytes],
        *,
        epoch_offset_ns: int,
        run_info: Mapping[str, str],
        config: Mapping[str, Any],
        internal_names: Sequence[str],
        options: LogOptions | None = None,
        robot_shape: RobotShape | None = None,
        live: LiveView | None = None,
    ) -> None:
        """With `live`, every message also goes to that live view as it is taken; the writer
        stops the server when it closes."""
        opts = options or LogOptions()
        self._live = live
        self._schemas: dict[int, tuple[str, str, bytes]] = {}
        self._own_stream = isinstance(output, str | Path)
        self._path = Path(output) if isinstance(output, str | Path) else None
        # Readable too: a file deleted under the writer is written again from it at the end.
        self._stream: IO[bytes] = (
            open(output, "w+b")  # noqa: SIM115 - closed in close()
            if isinstance(output, str | Path)
            else output
        )
        self._writer = Writer(
            self._stream, chunk_size=opts.chunk_size_bytes, compression=CompressionType.ZSTD
        )
        self._writer.start(profile=PROFILE, library=f"afsmc-hil {__version__}")
        self._offset_ns = epoch_offset_ns
        self._flush_interval_ns = int(opts.flush_interval_s * 1e9)
        self._flush_bytes = opts.chunk_size_bytes
        self._last_flush_ns: int | None = None
        # Messages not yet handed to the MCAP writer: the poses' and the others'.
        self._poses: list[tuple[int, int, bytes]] = []
        self._others: list[tuple[int, int, bytes]] = []
        self._pending_bytes = 0
        self.internal_names = tuple(internal_names)
        self._controller = controller_message(self.internal_names)
        self.messages_written = 0
        self._closed = False
        pose_id = self._json_schema(POSE_IN_FRAME_SCHEMA)
        self._ch_est = self._channel(TOPIC_POSE_ESTIMATED, pose_id, "json")
        self._ch_ref = self._channel(TOPIC_POSE_REFERENCE, pose_id, "json")
        self._ch_true = self._channel(TOPIC_POSE_TRUE, pose_id, "json")
        self._ch_ctrl = self._channel(TOPIC_CONTROLLER, self._cdr_schema(self._controller), "cdr")
        self._ch_timing = self._channel(TOPIC_TIMING, self._cdr_schema(TIMING_MESSAGE), "cdr")
        can_id = self._cdr_schema(CAN_FRAME_MESSAGE)
        self._ch_rx = self._channel(TOPIC_CAN_RX, can_id, "cdr")
        self._ch_tx = self._channel(TOPIC_CAN_TX, can_id, "cdr")
        self._ch_log = self._channel(TOPIC_LOG, self._json_schema(LOG_SCHEMA), "json")
        self._ch_tf = self._channel(TOPIC_TF, self._json_schema(FRAME_TRANSFORM_SCHEMA), "json")
        self._ch_scene = self._channel(TOPIC_SCENE, self._json_schema(SCENE_UPDATE_SCHEMA), "json")
        self._pose_channels = frozenset(
            (self._ch_est, self._ch_ref, self._ch_true, self._ch_tf, self._ch_scene)
        )
        self._scene = SceneFeed(
            robot_shape or RobotShape(), opts.transform_rate_hz, opts.scene_rate_hz
        )
        self._writer.add_metadata("afsmc.run", {**run_info, "version": __version__})
        self._writer.add_metadata("afsmc.config", {"json": json.dumps(config, sort_keys=True)})

    def _json_schema(self, schema: Mapping[str, Any]) -> int:
        return self._schema(str(schema["title"]), "jsonschema", json.dumps(schema).encode())

    def _cdr_schema(self, message: FixedMessage) -> int:
        return self._schema(message.name, "ros2msg", message.schema_text().encode())

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = int(self._writer.register_schema(name, encoding, data))
        self._schemas[schema_id] = (name, encoding, data)
        return schema_id

    def _channel(self, topic: str, schema_id: int, encoding: str) -> int:
        channel_id = int(self._writer.register_channel(topic, encoding, schema_id))
        if self._live is not None:
            self._live.add_channel(channel_id, topic, encoding, self._schemas[schema_id])
        return channel_id

    def _add(self, channel_id: int, t_ns: int, data: bytes) -> None:
        if self._live is not None:
            self._live.log(channel_id, t_ns, data)
        group = self._poses if channel_id in self._pose_channels else self._others
        group.append((channel_id, t_ns, data))
        self._pending_bytes += len(data)
        self.messages_written += 1
        if self._last_flush_ns is None:
            self._last_flush_ns = t_ns
        elif (
            t_ns - self._last_flush_ns >= self._flush_interval_ns
            or self._pending_bytes >= self._flush_bytes
        ):
            self._write_pending()
            self._last_flush_ns = t_ns

    def _write_pending(self) -> None:
        """Both groups into chunks of their own, each closed at its end."""
        add = self._writer.add_message
        for group in (self._poses, self._others):
            if group:
                for channel_id, t_ns, data in group:
                    add(channel_id, log_time=t_ns, data=data, publish_time=t_ns)
                self._writer.flush()  # type: ignore[no-untyped-call]
                group.clear()
        self._pending_bytes = 0

    def write(self, record: Record) -> None:
        """Write one record of any kind."""
        if isinstance(record, CycleRecord):
            self.write_cycle(record)
        elif isinstance(record, CanRecord):
            t_ns = record.t_ns + self._offset_ns
            sec, nsec = divmod(t_ns, 1_000_000_000)
            data = record.data[:8]  # classic CAN: a longer payload cannot have been on the bus
            self._add(
                self._ch_tx if record.tx else self._ch_rx,
                t_ns,
                CAN_FRAME_MESSAGE.pack(
                    sec, nsec, record.arbitration_id, len(data), *data.ljust(8, b"\0")
                ),
            )
        elif isinstance(record, TruePoseRecord):
            t_ns = record.t_ns + self._offset_ns
            self._add(
                self._ch_true, t_ns, _pose_json(t_ns, record.x_m, record.y_m, record.theta_rad)
            )
        else:
            t_ns = record.t_ns + self._offset_ns
            sec, nsec = divmod(t_ns, 1_000_000_000)
            message = {
                "timestamp": {"sec": sec, "nsec": nsec},
                "level": int(record.level),
                "message": record.message,
                "name": record.name,
                "file": "",
                "line": 0,
            }
            self._add(self._ch_log, t_ns, json.dumps(message, separators=(",", ":")).encode())

    def write_cycle(self, rec: CycleRecord) -> None:
        t_ns = rec.deadline_ns + self._offset_ns
        sec, nsec = divmod(t_ns, 1_000_000_000)
        self._add(self._ch_est, t_ns, _pose_json(t_ns, rec.x_m, rec.y_m, rec.theta_rad))
        self._add(self._ch_ref, t_ns, _pose_json(t_ns, rec.ref_x_m, rec.ref_y_m, rec.ref_theta_rad))
        # CycleRecord's fields 8 to 22, x_m to true_theta_rad, are CONTROLLER_FIELDS in order.
        self._add(
            self._ch_ctrl,
            t_ns,
            self._controller.pack(sec, nsec, rec.cycle, rec.t_s, *rec[8:23], *rec.internals),
        )
        self._add(
            self._ch_timing,
            t_ns,
            TIMING_MESSAGE.pack(
                sec,
                nsec,
                rec.cycle,
                rec.deadline_ns,
                rec.lateness_ns / 1e3,
                rec.compute_ns / 1e3,
                rec.send_ns / 1e3,
                rec.overrun,
                rec.encoder_missed,
            ),
        )
        self._write_scene(rec, t_ns)

    def _write_scene(self, rec: CycleRecord, t_ns: int) -> None:
        """The cycle's points on the paths, and the transforms and the scene when due."""
        feed = self._scene
        scene = feed.scene
        scene.add((rec.x_m, rec.y_m), (rec.ref_x_m, rec.ref_y_m))
        has_true = math.isfinite(rec.true_x_m)
        if has_true:
            scene.true.add(rec.true_x_m, rec.true_y_m)
        if feed.transforms_due(t_ns):
            tf = self._ch_tf
            self._add(
                tf, t_ns, frame_transform_json(t_ns, FRAME_BASE, rec.x_m, rec.y_m, rec.theta_rad)
            )
            self._add(
                tf,
                t_ns,
                frame_transform_json(
                    t_ns, FRAME_REFERENCE, rec.ref_x_m, rec.ref_y_m, rec.ref_theta_rad
                ),
            )
            if has_true:
                self._add(
                    tf,
                    t_ns,
                    frame_transform_json(
                        t_ns, FRAME_TRUE, rec.true_x_m, rec.true_y_m, rec.true_theta_rad
                    ),
                )
        if feed.scene_due(t_ns):
            self._add(self._ch_scene, t_ns, scene.update_json(t_ns))

    def close(self, summary: Mapping[str, str] | None = None) -> None:
        """Finish the file: summary metadata, index, footer. Safe to call twice. A file the
        writer opened itself is closed even when finishing it fails (a full disk), and the
        error goes on up."""
        if self._closed:
            return
        self._closed = True
        if self._live is not None:
            self._live.close()
        try:
            self._finish(summary)
        except BaseException:
            if self._own_stream:
                with contextlib.suppress(OSError):  # the same disk: what is buffered may not fit
                    self._stream.close()
            raise
        if self._own_stream:
            self._stream.close()

    def _finish(self, summary: Mapping[str, str] | None) -> None:
        self._write_pending()
        if summary is not None:
            self._writer.add_metadata("afsmc.summary", dict(summary))
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._stream.flush()
        if self._own_stream and os.fstat(self._stream.fileno()).st_nlink == 0:
            self._write_again_under_its_name()

    def _write_again_under_its_name(self) -> None:
        """The file lost its name while it was written (its folder removed, the file deleted):
        the finished log is copied from the open file to where the run said it would be."""
        assert self._path is not None
        self._path.parent.mkdir(parents=True, exist_ok=True)
        self._stream.seek(0)
        with open(self._path, "xb") as copy:  # a new file of that name is left alone
            shutil.copyfileobj(self._stream, copy)

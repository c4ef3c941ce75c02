"""The run log: one MCAP file per run, written from records the control loop hands over.

Topics (all JSON-encoded, schemas in JSON Schema so Foxglove opens them without set-up):

- `/afsmc/pose/estimated` (foxglove.PoseInFrame): odometry pose of the axle midpoint,
  frame `odom`;
- `/afsmc/pose/reference` (foxglove.PoseInFrame): the reference sampled at the deadline;
- `/afsmc/pose/true` (foxglove.PoseInFrame): the emulator's true pose, on the emulator only;
- `/afsmc/controller` (afsmc.ControllerState): estimate, reference, torques, internals;
- `/afsmc/timing` (afsmc.CycleTiming): deadline, wake-up lateness, compute time, misses;
- `/afsmc/can/rx`, `/afsmc/can/tx` (afsmc.CanFrame): every raw CAN frame received / sent;
- `/afsmc/log` (foxglove.Log): daemon state changes, warnings and faults.

Metadata records: `afsmc.run` (version, controller, scenario, rate, clock), `afsmc.config` (the
whole configuration as JSON) and, when the run ends in order, `afsmc.summary`.

Log times are nanoseconds since the Unix epoch: the loop's clock plus an offset fixed at start.
Chunks are closed by size and by time (`flush_interval_s` of log time), so a process killed
outright loses at most that much; a run that ends in order leaves a complete, indexed file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import IO, Any, NamedTuple

from mcap.writer import CompressionType, Writer

from afsmc_hil import __version__

PROFILE = "afsmc-hil"
TOPIC_POSE_ESTIMATED = "/afsmc/pose/estimated"
TOPIC_POSE_REFERENCE = "/afsmc/pose/reference"
TOPIC_POSE_TRUE = "/afsmc/pose/true"
TOPIC_CONTROLLER = "/afsmc/controller"
TOPIC_TIMING = "/afsmc/timing"
TOPIC_CAN_RX = "/afsmc/can/rx"
TOPIC_CAN_TX = "/afsmc/can/tx"
TOPIC_LOG = "/afsmc/log"
POSE_FRAME_ID = "odom"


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
    compute_ns: int  # wake-up to TORQUE sent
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

CONTROLLER_FIELDS = (
    "x_m",
    "y_m",
    "theta_rad",
    "v_m_s",
    "w_rad_s",
    "ref_x_m",
    "ref_y_m",
    "ref_theta_rad",
    "ref_v_m_s",
    "ref_w_rad_s",
    "torque_right_nm",
    "torque_left_nm",
)

CAN_FRAME_SCHEMA: dict[str, Any] = {
    "title": "afsmc.CanFrame",
    "description": "One classic CAN frame as seen by the daemon",
    "type": "object",
    "properties": {
        "timestamp": _time_schema(),
        "id": {"type": "integer", "description": "11-bit arbitration identifier"},
        "dlc": {"type": "integer", "minimum": 0, "maximum": 8},
        "data": {"type": "string", "description": "payload as lower-case hex"},
    },
}

TIMING_SCHEMA: dict[str, Any] = {
    "title": "afsmc.CycleTiming",
    "description": "Timing of one control cycle",
    "type": "object",
    "properties": {
        "timestamp": _time_schema(),
        "cycle": {"type": "integer"},
        "deadline_ns": {"type": "integer", "description": "deadline on the loop's clock"},
        "lateness_us": {"type": "number", "description": "wake-up time minus deadline"},
        "compute_us": {"type": "number", "description": "wake-up to TORQUE sent"},
        "overrun": {"type": "boolean", "description": "the cycle ran past the next deadline"},
        "encoder_missed": {"type": "integer", "description": "drivers missed this cycle"},
    },
}


def controller_schema(internal_names: Sequence[str]) -> dict[str, Any]:
    """afsmc.ControllerState: fixed fields plus the controller's own internals (all numbers)."""
    props: dict[str, Any] = {
        "timestamp": _time_schema(),
        "cycle": {"type": "integer"},
        "t_s": {"type": "number", "description": "time on the reference, 0 when RUNNING starts"},
    }
    for name in (*CONTROLLER_FIELDS, *internal_names):
        props[name] = {"type": "number"}
    return {
        "title": "afsmc.ControllerState",
        "description": "Estimate, reference, torques and controller internals of one cycle",
        "type": "object",
        "properties": props,
    }


@dataclass(frozen=True, slots=True)
class LogOptions:
    """How the MCAP file is chunked."""

    chunk_size_bytes: int = 256 * 1024
    flush_interval_s: float = 0.25


def _stamp(t_ns: int) -> dict[str, int]:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _pose(t_ns: int, x: float, y: float, theta: float) -> dict[str, Any]:
    half = 0.5 * theta
    return {
        "timestamp": _stamp(t_ns),
        "frame_id": POSE_FRAME_ID,
        "pose": {
            "position": {"x": x, "y": y, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
        },
    }


def _finite(value: float) -> float | None:
    # JSON has no NaN or infinity; a non-finite value is logged as null rather than lost.
    return value if math.isfinite(value) else None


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
    ) -> None:
        opts = options or LogOptions()
        self._own_stream = isinstance(output, str | Path)
        self._stream: IO[bytes] = (
            open(output, "wb")  # noqa: SIM115 - closed in close()
            if isinstance(output, str | Path)
            else output
        )
        self._writer = Writer(
            self._stream, chunk_size=opts.chunk_size_bytes, compression=CompressionType.ZSTD
        )
        self._writer.start(profile=PROFILE, library=f"afsmc-hil {__version__}")
        self._offset_ns = epoch_offset_ns
        self._flush_interval_ns = int(opts.flush_interval_s * 1e9)
        self._last_flush_ns: int | None = None
        self.internal_names = tuple(internal_names)
        self.messages_written = 0
        self._closed = False
        schema = self._schema
        pose_id = schema(POSE_IN_FRAME_SCHEMA)
        self._ch_est = self._channel(TOPIC_POSE_ESTIMATED, pose_id)
        self._ch_ref = self._channel(TOPIC_POSE_REFERENCE, pose_id)
        self._ch_true = self._channel(TOPIC_POSE_TRUE, pose_id)
        self._ch_ctrl = self._channel(TOPIC_CONTROLLER, schema(controller_schema(internal_names)))
        self._ch_timing = self._channel(TOPIC_TIMING, schema(TIMING_SCHEMA))
        can_id = schema(CAN_FRAME_SCHEMA)
        self._ch_rx = self._channel(TOPIC_CAN_RX, can_id)
        self._ch_tx = self._channel(TOPIC_CAN_TX, can_id)
        self._ch_log = self._channel(TOPIC_LOG, schema(LOG_SCHEMA))
        self._writer.add_metadata("afsmc.run", {**run_info, "version": __version__})
        self._writer.add_metadata("afsmc.config", {"json": json.dumps(config, sort_keys=True)})

    def _schema(self, schema: Mapping[str, Any]) -> int:
        data = json.dumps(schema).encode()
        return int(self._writer.register_schema(str(schema["title"]), "jsonschema", data))

    def _channel(self, topic: str, schema_id: int) -> int:
        return int(self._writer.register_channel(topic, "json", schema_id))

    def _add(self, channel_id: int, t_ns: int, message: Mapping[str, Any]) -> None:
        data = json.dumps(message, separators=(",", ":")).encode()
        self._writer.add_message(channel_id, log_time=t_ns, data=data, publish_time=t_ns)
        self.messages_written += 1
        if self._last_flush_ns is None:
            self._last_flush_ns = t_ns
        elif t_ns - self._last_flush_ns >= self._flush_interval_ns:
            self._writer.flush()  # type: ignore[no-untyped-call]
            self._last_flush_ns = t_ns

    def write(self, record: Record) -> None:
        """Write one record of any kind."""
        if isinstance(record, CycleRecord):
            self.write_cycle(record)
        elif isinstance(record, CanRecord):
            t_ns = record.t_ns + self._offset_ns
            self._add(
                self._ch_tx if record.tx else self._ch_rx,
                t_ns,
                {
                    "timestamp": _stamp(t_ns),
                    "id": record.arbitration_id,
                    "dlc": len(record.data),
                    "data": record.data.hex(),
                },
            )
        elif isinstance(record, TruePoseRecord):
            t_ns = record.t_ns + self._offset_ns
            self._add(self._ch_true, t_ns, _pose(t_ns, record.x_m, record.y_m, record.theta_rad))
        else:
            t_ns = record.t_ns + self._offset_ns
            self._add(
                self._ch_log,
                t_ns,
                {
                    "timestamp": _stamp(t_ns),
                    "level": int(record.level),
                    "message": record.message,
                    "name": record.name,
                    "file": "",
                    "line": 0,
                },
            )

    def write_cycle(self, rec: CycleRecord) -> None:
        t_ns = rec.deadline_ns + self._offset_ns
        stamp = _stamp(t_ns)
        self._add(self._ch_est, t_ns, _pose(t_ns, rec.x_m, rec.y_m, rec.theta_rad))
        self._add(self._ch_ref, t_ns, _pose(t_ns, rec.ref_x_m, rec.ref_y_m, rec.ref_theta_rad))
        ctrl: dict[str, Any] = {"timestamp": stamp, "cycle": rec.cycle, "t_s": rec.t_s}
        for name in CONTROLLER_FIELDS:
            ctrl[name] = _finite(getattr(rec, name))
        for name, value in zip(self.internal_names, rec.internals, strict=True):
            ctrl[name] = _finite(value)
        self._add(self._ch_ctrl, t_ns, ctrl)
        self._add(
            self._ch_timing,
            t_ns,
            {
                "timestamp": stamp,
                "cycle": rec.cycle,
                "deadline_ns": rec.deadline_ns,
                "lateness_us": rec.lateness_ns / 1e3,
                "compute_us": rec.compute_ns / 1e3,
                "overrun": rec.overrun,
                "encoder_missed": rec.encoder_missed,
            },
        )

    def close(self, summary: Mapping[str, str] | None = None) -> None:
        """Finish the file: summary metadata, index, footer. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        if summary is not None:
            self._writer.add_metadata("afsmc.summary", dict(summary))
        self._writer.finish()  # type: ignore[no-untyped-call]
        if self._own_stream:
            self._stream.close()
        else:
            self._stream.flush()

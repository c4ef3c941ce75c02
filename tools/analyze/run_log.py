"""A run log read back: run metadata, the cycles as numpy columns, CAN frames and log lines.

The shell around `mcap_scan` and `numbers`: it reads the file, keeps only the topics asked for,
and turns each topic's messages into columns, so an hour-long log is never held as Python
objects. CDR channels (fixed-size messages, laid out from the file's own `ros2msg` schema by
`afsmc_hil.runlog.cdr`) are read a chunk at a time as numpy records; JSON channels in batches of a
few megabytes by `numbers`. Columns are named as in the message (`x_m`, `torque_left_nm`,
`pose.position.x`, `timestamp.sec`), plus `log_time_ns`; integers are int64, other numbers
float64, a CAN payload goes to `RunLog.can_data`. Asked for, each message's place in the file
goes to `RunLog.file_order`, for merging channels whose messages share a log time.
"""

from __future__ import annotations

import itertools
import json
import math
import mmap
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from afsmc_hil.runlog import (
    CONTROLLER_FIELDS,
    PROFILE,
    TOPIC_CAN_RX,
    TOPIC_CAN_TX,
    TOPIC_CONTROLLER,
    TOPIC_LOG,
    TOPIC_POSE_ESTIMATED,
    TOPIC_POSE_REFERENCE,
    TOPIC_POSE_TRUE,
    TOPIC_TIMING,
)
from afsmc_hil.runlog.cdr import FixedMessage, MessageDefinitionError, parse_ros2msg

from . import numbers
from .errors import UnreadableLog
from .mcap_scan import Channel, ChunkMessages, Loss, ScanResult, Skip, records_at, scan

ALL_TOPICS = (
    TOPIC_POSE_ESTIMATED,
    TOPIC_POSE_REFERENCE,
    TOPIC_POSE_TRUE,
    TOPIC_CONTROLLER,
    TOPIC_TIMING,
    TOPIC_CAN_RX,
    TOPIC_CAN_TX,
    TOPIC_LOG,
)
_BATCH_BYTES = 4 << 20
RECOVERED = "afsmc.recovered"
"""The metadata record `afsmc-analyze recover` adds to a log it wrote again: what was lost."""
Columns = dict[str, np.ndarray]


@dataclass(frozen=True)
class LogLine:
    t_ns: int
    level: int
    name: str
    message: str


@dataclass
class RunLog:
    path: Path
    file_size: int
    complete: bool
    loss: Loss | None
    run_info: dict[str, str]
    config: dict[str, Any]
    summary: dict[str, str] | None
    message_counts: dict[str, int]
    topics: dict[str, Columns] = field(default_factory=dict)
    can_data: dict[str, np.ndarray] = field(default_factory=dict)  # topic -> (n, 8) uint8
    log_lines: list[LogLine] = field(default_factory=list)
    field_names: dict[str, list[str]] = field(default_factory=dict)
    derived: dict[str, np.ndarray] = field(default_factory=dict)  # figures computed once
    # topic -> each message's place in the file (chunk number << 32 | offset in the chunk), so
    # that messages of several topics with one log time sort as they were written
    file_order: dict[str, np.ndarray] = field(default_factory=dict)
    skipped: list[Skip] = field(default_factory=list)  # damage read past with `salvage`
    recovered: dict[str, str] | None = None  # the RECOVERED record of a log written again

    @property
    def rate_hz(self) -> float:
        return float(self.run_info.get("rate_hz", "nan"))

    @property
    def tool(self) -> str | None:
        """The tool that wrote a log that is not a control run (afsmc-bringup's `--log`)."""
        return self.run_info.get("tool")

    @property
    def controller(self) -> str:
        return self.run_info.get("controller", "?")

    @property
    def scenario(self) -> str:
        return self.run_info.get("scenario", "?")

    def columns(self, topic: str) -> Columns:
        return self.topics.get(topic, {})

    def internal_names(self) -> list[str]:
        """The controller's own internals: the controller columns after the fixed ones."""
        names = self.field_names.get(TOPIC_CONTROLLER, [])
        if CONTROLLER_FIELDS[-1] not in names:
            return []
        return names[names.index(CONTROLLER_FIELDS[-1]) + 1 :]


class _CdrTopicReader:
    """One CDR topic's fixed-size messages, read per chunk as numpy records."""

    def __init__(
        self, topic: str, message: FixedMessage, wanted: Collection[str] | None, order: bool
    ) -> None:
        self.topic = topic
        self.message = message
        self.order: list[np.ndarray] | None = [] if order else None
        self.names = [c.name for c in message.columns if c.count == 1]
        self._keep = [n for n in self.names if wanted is None or n in wanted]
        self._array = [c.name for c in message.columns if c.count > 1]
        self._out: dict[str, list[np.ndarray]] = {}
        self.lines: list[LogLine] = []
        self.count = 0

    def add(
        self, chunk: ChunkMessages, entry: tuple[np.ndarray, np.ndarray, np.ndarray], place: int
    ) -> None:
        times, starts, ends = entry
        if self.order is not None:
            self.order.append((place << 32) + starts)
        size = self.message.size
        if np.any(ends - starts != size):
            bad = int(np.count_nonzero(ends - starts != size))
            raise UnreadableLog(
                f"{bad} message(s) on {self.topic} are not {size} bytes long, as its schema "
                f"{self.message.name} lays them out"
            )
        rows = records_at(chunk.data, self.message.dtype, starts)
        out = self._out
        out.setdefault("log_time_ns", []).append(times)
        for name in self._keep:
            out.setdefault(name, []).append(rows[name])
        for name in self._array:
            out.setdefault(name, []).append(rows[name])
        self.count += times.size

    def finish(self) -> tuple[Columns, np.ndarray | None]:
        cols: Columns = {}
        data = None
        for name, parts in self._out.items():
            values = np.concatenate(parts)
            if name in self._array:
                data = values if name == "data" else data
                continue
            kind = np.int64 if values.dtype.kind in "iu" else np.float64
            cols[name] = values.astype(kind, copy=False)
        return cols, data


def _cdr_reader(
    chunk: ChunkMessages, channel: Channel, wanted: Collection[str] | None, order: bool
) -> _CdrTopicReader:
    schema = chunk.schemas.get(channel.schema_id)
    if schema is None or schema.encoding != "ros2msg":
        found = "no schema" if schema is None else f"a {schema.encoding!r} schema"
        raise UnreadableLog(f"{channel.topic}: CDR messages with {found}, not ros2msg")
    try:
        message = parse_ros2msg(schema.name, schema.data.decode())
    except (MessageDefinitionError, UnicodeDecodeError) as exc:
        raise UnreadableLog(f"{channel.topic}: schema {schema.name} cannot be read: {exc}") from exc
    return _CdrTopicReader(channel.topic, message, wanted, order)


class _TopicReader:
    """One JSON topic's messages, gathered per chunk and turned into columns per batch."""

    def __init__(
        self, topic: str, wanted: Collection[str] | None, exact: bool, order: bool
    ) -> None:
        self.topic = topic
        self.order: list[np.ndarray] | None = [] if order else None
        self.wanted = wanted
        self.exact = exact
        self.names: list[str] | None = None
        self.strings: list[str] = []
        self._parts: list[bytes] = []
        self._times: list[np.ndarray] = []
        self._lengths: list[np.ndarray] = []
        self._pending_bytes = 0
        self._out: dict[str, list[np.ndarray]] = {}
        self._hex: list[np.ndarray] = []
        self.lines: list[LogLine] = []
        self.count = 0

    def add(
        self, chunk: ChunkMessages, entry: tuple[np.ndarray, np.ndarray, np.ndarray], place: int
    ) -> None:
        times, starts, ends = entry
        if self.order is not None:
            self.order.append((place << 32) + starts)
        view = chunk.view
        part = b"".join([view[a:b] for a, b in zip(starts.tolist(), ends.tolist(), strict=True)])
        if self.names is None:
            first = part[: int(ends[0] - starts[0])]
            self.names, self.strings = numbers.leaf_names(first)
        self._parts.append(part)
        self._times.append(times)
        self._lengths.append(ends - starts)
        self._pending_bytes += len(part)
        self.count += times.size
        if self._pending_bytes >= _BATCH_BYTES:
            self._decode()

    def _decode(self) -> None:
        if not self._parts:
            return
        raw = b"".join(self._parts)
        times = np.concatenate(self._times)
        lengths = np.concatenate(self._lengths)
        self._parts, self._times, self._lengths, self._pending_bytes = [], [], [], 0
        self._out.setdefault("log_time_ns", []).append(times)
        if self.topic == TOPIC_LOG:
            self._decode_lines(raw, times, lengths)
            return
        assert self.names is not None
        wanted = [n for n in self.names if self.wanted is None or n in self.wanted]
        buf = np.frombuffer(numbers.normalise_literals(raw), dtype=np.uint8)
        cols = None if self.exact else numbers.columns(buf, times.size, self.names, wanted)
        if cols is None:
            cols = self._decode_slowly(raw, lengths, wanted)
        for name, values in cols.items():
            self._out.setdefault(name, []).append(values)
        if "data" in self.strings:
            _, _, string_starts = numbers.value_spans(buf)
            dlc = (
                cols["dlc"] if "dlc" in cols else self._decode_slowly(raw, lengths, ["dlc"])["dlc"]
            )
            self._hex.append(numbers.hex_bytes(buf, string_starts, dlc.astype(np.int64)))

    def _decode_slowly(self, raw: bytes, lengths: np.ndarray, wanted: list[str]) -> Columns:
        bounds = np.concatenate([[0], np.cumsum(lengths)]).tolist()
        rows = [json.loads(raw[a:b]) for a, b in itertools.pairwise(bounds)]

        def leaf(message: dict[str, Any], name: str) -> float:
            value: Any = message
            for key in name.split("."):
                value = value.get(key) if isinstance(value, dict) else None
            return math.nan if value is None else float(value)

        return {name: np.array([leaf(r, name) for r in rows], dtype=float) for name in wanted}

    def _decode_lines(self, raw: bytes, times: np.ndarray, lengths: np.ndarray) -> None:
        bounds = np.concatenate([[0], np.cumsum(lengths)]).tolist()
        for t, (a, b) in zip(times.tolist(), itertools.pairwise(bounds), strict=True):
            m = json.loads(raw[a:b])
            self.lines.append(LogLine(t, int(m["level"]), str(m["name"]), str(m["message"])))

    def finish(self) -> tuple[Columns, np.ndarray | None]:
        self._decode()
        cols = {name: np.concatenate(parts) for name, parts in self._out.items()}
        if "log_time_ns" in cols:
            cols["log_time_ns"] = cols["log_time_ns"].astype(np.int64)
        hex_data = np.concatenate(self._hex) if self._hex else None
        return cols, hex_data


def read_run_log(
    path: Path,
    *,
    topics: Collection[str] = ALL_TOPICS,
    wanted: dict[str, Collection[str]] | None = None,
    exact: bool = False,
    progress: Callable[[int, int], None] | None = None,
    verify: bool = False,
    file_order: bool = False,
    salvage: bool = False,
) -> RunLog:
    """Read `path`: the given topics (each restricted to `wanted[topic]` columns if given);
    with `verify`, every chunk read checked against its CRC-32; with `file_order`, each
    message's place in the file kept in `RunLog.file_order`; with `salvage`, damage read past
    (`RunLog.skipped`) rather than refused."""
    raw = map_file(path)
    readers: dict[int, _TopicReader | _CdrTopicReader] = {}
    counts: dict[int, int] = {}
    result_channels: dict[int, str] = {}

    current = [0]  # the channel being read, for the error message
    chunks_read = [0]  # chunks handed over so far: they come in file order

    def on_chunk(chunk: ChunkMessages) -> None:
        try:
            read_chunk(chunk)
        except _DECODE_ERRORS as exc:
            topic = result_channels.get(current[0], f"channel {current[0]}")
            raise UnreadableLog(f"{topic}: a message cannot be read ({_cause(exc)})") from exc

    def read_chunk(chunk: ChunkMessages) -> None:
        place = chunks_read[0]
        chunks_read[0] += 1
        for channel_id, count in chunk.counts.items():
            counts[channel_id] = counts.get(channel_id, 0) + count
        for channel_id, entry in chunk.by_channel.items():
            current[0] = channel_id
            reader = readers.get(channel_id)
            if reader is None and channel_id not in result_channels:
                channel = chunk.channels.get(channel_id)
                topic = channel.topic if channel is not None else ""
                result_channels[channel_id] = topic
                if channel is not None and topic in topics:
                    columns = (wanted or {}).get(topic)
                    reader = readers[channel_id] = (
                        _cdr_reader(chunk, channel, columns, file_order)
                        if channel.message_encoding == "cdr"
                        else _TopicReader(topic, columns, exact, file_order)
                    )
            if reader is not None and entry[0].size:
                reader.add(chunk, entry, place)

    try:
        scanned = scan(
            raw,
            on_chunk,
            progress,
            wanted=lambda channel: channel.topic in topics,
            verify=verify,
            salvage=salvage,
        )
    except UnreadableLog as exc:
        raise UnreadableLog(f"{path}: {exc}") from exc
    run = _run_log(path, scanned, counts)
    _check_metadata(run, scanned.metadata)
    for reader in readers.values():
        _finish(run, reader)
    return run


def _run_log(path: Path, scanned: ScanResult, counts: dict[int, int]) -> RunLog:
    """The run log `scanned` is, its topics still to be filled in."""
    if scanned.profile != PROFILE:
        raise UnreadableLog(
            f"{path}: an MCAP file, but not an afsmc-hil run log (profile {scanned.profile!r})"
        )
    run = RunLog(
        path=path,
        file_size=scanned.file_size,
        complete=_whole(scanned),
        loss=scanned.loss,
        run_info=scanned.metadata.get("afsmc.run", {}),
        config=_metadata_json(path, scanned.metadata, "afsmc.config", "json", "{}"),
        summary=scanned.metadata.get("afsmc.summary"),
        message_counts={
            ch.topic: counts.get(ch_id, 0) for ch_id, ch in sorted(scanned.channels.items())
        },
        skipped=scanned.skipped,
        recovered=scanned.metadata.get(RECOVERED),
    )
    return run


def _finish(run: RunLog, reader: _TopicReader | _CdrTopicReader) -> None:
    """A topic's columns, CAN payloads, file order and log lines into `run`."""
    try:
        cols, hex_data = reader.finish()
    except _DECODE_ERRORS as exc:
        raise UnreadableLog(
            f"{run.path}: {reader.topic}: a message cannot be read ({_cause(exc)})"
        ) from exc
    run.topics[reader.topic] = cols
    run.field_names[reader.topic] = list(reader.names or [])
    if hex_data is not None:
        run.can_data[reader.topic] = hex_data
    if reader.order is not None:
        run.file_order[reader.topic] = (
            np.concatenate(reader.order) if reader.order else np.zeros(0, dtype=np.int64)
        )
    run.log_lines.extend(reader.lines)


def map_file(path: Path) -> bytes | mmap.mmap:
    """The file's bytes, mapped, not read: an hour-long log is gigabytes, and only the chunks
    wanted are ever touched. An empty file cannot be mapped."""
    try:
        with path.open("rb") as f:
            if not path.stat().st_size:
                return b""
            return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    except OSError as exc:
        raise UnreadableLog(f"{path}: cannot read ({exc.strerror or exc})") from exc


def _whole(scanned: ScanResult) -> bool:
    """Whether the file holds the whole log as its writer finished it: read to its data end,
    no damage skipped, not written again by `recover` from a log that was not whole."""
    return scanned.complete and not scanned.skipped and RECOVERED not in scanned.metadata


# What a damaged message or metadata value raises while it is decoded: JSON and UTF-8 errors
# are ValueErrors, as is numpy's "could not convert string to float".
_DECODE_ERRORS = (ValueError, KeyError, IndexError, TypeError, AttributeError, OverflowError)

# The run record's numbers, which the figures read as floats.
_RUN_INFO_NUMBERS = ("rate_hz", "torque_limit_nm", "settle_band_m", "steady_start_s")


def _cause(exc: BaseException) -> str:
    """What a decoding error says, on one line of bounded length."""
    text = f"no key {exc}" if isinstance(exc, KeyError) else str(exc)
    text = " ".join(text.split())
    return text if len(text) <= 120 else text[:117] + "..."


def _metadata_json(
    path: Path, metadata: dict[str, dict[str, str]], name: str, key: str, default: str
) -> Any:
    text = metadata.get(name, {}).get(key, default)
    try:
        return json.loads(text)
    except ValueError as exc:
        raise UnreadableLog(f"{path}: metadata {name} {key!r} is not JSON ({exc})") from exc


def _check_metadata(run: RunLog, metadata: dict[str, dict[str, str]]) -> None:
    """Refuse damaged metadata now, naming it, rather than fail in a figure later."""
    if not isinstance(run.config, dict):
        raise UnreadableLog(f"{run.path}: metadata afsmc.config is not a JSON object")
    for key in _RUN_INFO_NUMBERS:
        value = run.run_info.get(key)
        if value is None:
            continue
        try:
            float(value)
        except ValueError:
            raise UnreadableLog(
                f"{run.path}: metadata afsmc.run {key!r} is not a number ({value!r})"
            ) from None
    for key in ("timing", "metrics"):
        if run.summary is not None and run.summary.get(key):
            record = _metadata_json(run.path, metadata, "afsmc.summary", key, "{}")
            if not isinstance(record, dict):
                raise UnreadableLog(f"{run.path}: metadata afsmc.summary {key!r} is not an object")

"""A linear scan of an MCAP file's data section that survives a file cut short or damaged.

It walks the top-level records from the start (it never needs the summary section, which a
crashed writer never wrote), decompresses each chunk once, and finds each channel's messages
through the message index records that follow the chunk, so message data is sliced out with
numpy rather than record by record. A chunk without its message indexes (the last one of a cut
file) is walked record by record instead, and so are message records outside any chunk (a file
written without chunking), in runs of a few megabytes.

A record that cannot be read (opcode 0x00, which no record has, a length past the end of the
file, or contents that do not parse) is either where a file cut short ends or damage: damage
when the file goes on past it, that is when a readable chunk or metadata record follows (a
chunk whose CRC-32 matches its records, or whose records parse if it has none) or the file
ends with its footer. A cut file's loss is what follows its last complete record, with the
time span the partial chunk's header announced if that much was written. Damage is refused as
`UnreadableLog` naming the byte offset and what is wrong, never with an index or struct error;
with `salvage` it is skipped instead, up to the next readable record (a `Skip` each). Message
indexes are used only when they tile their chunk exactly (each message once, at a message
record of the indexed channel and time), else the chunk is walked, and a chunk whose records do
not fill it, or whose bytes do not decompress, is damaged.
"""

from __future__ import annotations

import mmap
import os
import re
import struct
import threading
import zlib
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import zstandard

from .errors import UnreadableLog

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_ATTACHMENT = 0x09
OP_METADATA = 0x0C
OP_DATA_END = 0x0F

_RECORD_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQI")
# opcode, record length, channel id, sequence, log time, publish time: then the data.
_MESSAGE_DATA_START = 1 + 8 + 2 + 4 + 8 + 8
_MESSAGE_FIXED = _MESSAGE_DATA_START - 9
_LENGTH = np.dtype("<u8")
_DECOMPRESS_THREADS = max(1, min(4, os.cpu_count() or 1))
_DECOMPRESS_AHEAD = 2 * _DECOMPRESS_THREADS
# More than any chunk the run log writes: a larger announced size is a damaged header.
_MAX_CHUNK_BYTES = 1 << 30
# Messages outside chunks (a file written without chunking) are read this many bytes at a time.
_LOOSE_RUN_BYTES = 16 << 20
# The records a damaged stretch is read past to: a chunk or a metadata record (see `_Scanner`).
_RESYNC_OPCODES = re.compile(b"[\x06\x0c]")
_FOOTER_LENGTH = 20  # summary start, summary offset start, summary CRC
_per_thread = threading.local()


@dataclass(frozen=True, slots=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True, slots=True)
class Channel:
    id: int
    topic: str
    message_encoding: str
    schema_id: int
    metadata: dict[str, str] = field(default_factory=dict, compare=False)


@dataclass(frozen=True, slots=True)
class Attachment:
    log_time_ns: int
    create_time_ns: int
    name: str
    media_type: str
    data: bytes


@dataclass(frozen=True, slots=True)
class Loss:
    """What a cut-short file lost after its last complete record."""

    bytes_lost: int
    start_ns: int | None  # the partial chunk's announced message times, when readable
    end_ns: int | None


@dataclass(frozen=True, slots=True)
class Skip:
    """A damaged stretch of the file that a salvaging scan read past."""

    offset: int  # of the damaged record
    bytes_skipped: int
    what: str  # the damaged record and what is wrong with it
    resumed_at: int | None  # the next readable record; None: none, the rest of the file skipped


@dataclass
class ChunkMessages:
    """The messages of one chunk, by channel: log times and slices of the chunk's bytes."""

    data: np.ndarray  # the decompressed chunk, uint8
    by_channel: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]  # times, starts, ends
    channels: dict[int, Channel]  # every channel met so far
    schemas: dict[int, Schema]  # every schema met so far
    counts: dict[int, int]  # messages per channel in this chunk, read or skipped

    @property
    def view(self) -> memoryview:
        """The decompressed chunk as a memoryview, to slice messages out of."""
        return memoryview(self.data)  # type: ignore[arg-type]


@dataclass
class ScanResult:
    profile: str
    library: str
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False  # the data end was reached
    loss: Loss | None = None
    file_size: int = 0
    skipped: list[Skip] = field(default_factory=list)  # damage read past (salvage only)
    attachments: list[Attachment] = field(default_factory=list)


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise ValueError(f"a string of {n} bytes runs past the end of its record")
    return bytes(buf[pos : pos + n]).decode(), pos + n


def _string_map(buf: memoryview, pos: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    end = pos + n
    out: dict[str, str] = {}
    while pos < end:
        key, pos = _string(buf, pos)
        value, pos = _string(buf, pos)
        out[key] = value
    return out, end


def _channel(content: memoryview) -> Channel:
    channel_id, schema_id = struct.unpack_from("<HH", content, 0)
    topic, pos = _string(content, 4)
    encoding, pos = _string(content, pos)
    metadata, _ = _string_map(content, pos)
    return Channel(channel_id, topic, encoding, schema_id, metadata)


def _attachment(content: memoryview) -> Attachment:
    log_time, create_time = struct.unpack_from("<QQ", content, 0)
    name, pos = _string(content, 16)
    media_type, pos = _string(content, pos)
    (n,) = struct.unpack_from("<Q", content, pos)
    if pos + 8 + n > len(content):
        raise ValueError(f"attachment data of {n} bytes runs past the end of its record")
    return Attachment(
        log_time, create_time, name, media_type, bytes(content[pos + 8 : pos + 8 + n])
    )


def _schema(content: memoryview) -> Schema:
    (schema_id,) = struct.unpack_from("<H", content, 0)
    name, pos = _string(content, 2)
    encoding, pos = _string(content, pos)
    (n,) = struct.unpack_from("<I", content, pos)
    if pos + 4 + n > len(content):
        raise ValueError(f"schema data of {n} bytes runs past the end of its record")
    return Schema(schema_id, name, encoding, bytes(content[pos + 4 : pos + 4 + n]))


def _decompress(compression: str, payload: memoryview, size: int, crc: int = 0) -> bytes:
    """A chunk's records, checked against the size and (when not 0) the CRC-32 its header
    announces: a damaged byte inside a chunk that still parses is not read as written."""
    if compression == "":
        data = bytes(payload)
    elif compression == "zstd":
        # One decompression context per thread, reused: making one costs as much as
        # decompressing a small chunk.
        decompressor = getattr(_per_thread, "zstd", None)
        if decompressor is None:
            decompressor = _per_thread.zstd = zstandard.ZstdDecompressor()
        try:
            data = bytes(decompressor.decompress(payload, max_output_size=size))
        except zstandard.ZstdError as exc:
            raise UnreadableLog(f"it does not decompress ({exc})") from exc
    elif compression == "lz4":
        raise UnreadableLog("lz4-compressed, which afsmc-hil does not write")
    else:
        raise UnreadableLog(f"unknown compression {compression!r}")
    if len(data) != size:
        raise UnreadableLog(f"it decompresses to {len(data)} bytes, its header announces {size}")
    if crc and zlib.crc32(data) != crc:
        raise UnreadableLog(
            f"its records have CRC-32 {zlib.crc32(data):08x}, its header announces {crc:08x}"
        )
    return data


class _DamagedChunk(Exception):
    """A chunk's records do not parse (raised inside the chunk, reported with its offset)."""


def _walk_chunk(
    data: bytes, channels: dict[int, Channel], schemas: dict[int, Schema]
) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Message positions of a chunk found by walking its records; notes its channels and
    schemas."""
    view = memoryview(data)
    rows: dict[int, list[tuple[int, int, int]]] = {}
    pos = 0
    while pos < len(data):
        if pos + 9 > len(data):
            raise _DamagedChunk(f"{len(data) - pos} stray bytes at its end")
        opcode, length = _RECORD_HEAD.unpack_from(view, pos)
        content = pos + 9
        if content + length > len(data):
            raise _DamagedChunk(
                f"the record at byte {pos} of the chunk ({length} bytes) runs past its end"
            )
        if opcode == OP_MESSAGE:
            if length < _MESSAGE_FIXED:
                raise _DamagedChunk(f"the message at byte {pos} of the chunk is {length} bytes")
            channel_id, _, log_time = struct.unpack_from("<HIQ", view, content)
            rows.setdefault(channel_id, []).append(
                (log_time, pos + _MESSAGE_DATA_START, content + length)
            )
        elif opcode == OP_CHANNEL:
            ch = _channel(view[content : content + length])
            channels[ch.id] = ch
        elif opcode == OP_SCHEMA:
            schema = _schema(view[content : content + length])
            schemas[schema.id] = schema
        pos = content + length
    out = {}
    for channel_id, items in rows.items():
        arr = np.array(items, dtype=np.int64).reshape(-1, 3)
        out[channel_id] = (arr[:, 0], arr[:, 1], arr[:, 2])
    return out


def records_at(data: np.ndarray, dtype: np.dtype, positions: np.ndarray) -> np.ndarray:
    """The `dtype` records that start at the byte `positions` of `data`, copied out at once.

    An array of `dtype` over `data` with a stride of one byte has a record starting at every
    byte; indexing it with the positions copies each record whole, many times faster than a
    Python slice per record or a numpy gather per byte. Positions must leave room for a whole
    record.
    """
    count = data.size - dtype.itemsize + 1
    if count <= 0:
        return np.zeros(0, dtype=dtype)
    # Copied as opaque records (numpy copies a structured record field by field), then viewed.
    raw = np.dtype((np.void, dtype.itemsize))
    every_byte: np.ndarray = np.ndarray((count,), dtype=raw, buffer=data, strides=(1,))
    records: np.ndarray = every_byte[positions].view(dtype)
    return records


def _from_indexes(
    data: bytes, indexes: dict[int, bytes], channels: dict[int, Channel], schemas: dict[int, Schema]
) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Message positions of a chunk from its message index records, all channels at once."""
    ids = list(indexes)
    pairs = np.frombuffer(b"".join(indexes.values()), dtype="<u8").reshape(-1, 2)
    buf = np.frombuffer(data, dtype=np.uint8)
    if not channels or not _tiles(buf, pairs, ids, [len(i) // 16 for i in indexes.values()]):
        # Schemas and channels share the chunk with messages (or an index is damaged): walk
        # it once to find them.
        return _walk_chunk(data, channels, schemas)
    pairs = pairs.astype(np.int64)
    offsets = pairs[:, 1]
    lengths = records_at(buf, _LENGTH, offsets + 1).astype(np.int64)
    starts = offsets + _MESSAGE_DATA_START
    ends = offsets + 9 + lengths
    out = {}
    first = 0
    for channel_id in ids:
        last = first + len(indexes[channel_id]) // 16
        out[channel_id] = (pairs[first:last, 0], starts[first:last], ends[first:last])
        first = last
    return out


def _tiles(buf: np.ndarray, pairs: np.ndarray, ids: list[int], per_channel: list[int]) -> bool:
    """Whether the index entries (log time, offset) are the chunk's messages exactly: every
    offset a message record of its channel with its log time, the records end to end from the
    chunk's first byte to its last, each once."""
    size = buf.size
    offsets = pairs[:, 1]
    if offsets.size == 0 or int(offsets.max()) > size - 9 - _MESSAGE_FIXED:
        return False
    offsets = offsets.astype(np.int64)
    lengths = records_at(buf, _LENGTH, offsets + 1)
    if int(lengths.max()) > size or np.any(lengths < _MESSAGE_FIXED):
        return False
    ends = offsets + 9 + lengths.astype(np.int64)
    # Distinct starts, each end another start or the chunk's end, and the first at byte 0: the
    # records follow one another from 0 to the end, each exactly once.
    starts = np.zeros(size + 1, dtype=bool)
    starts[offsets] = True
    starts[size] = True
    if (
        np.count_nonzero(starts) != offsets.size + 1
        or not starts[0]
        or int(ends.max()) > size
        or not starts[ends].all()
    ):
        return False
    channel = np.repeat(np.array(ids, dtype=np.int64), per_channel)
    return bool(
        np.all(buf[offsets] == OP_MESSAGE)
        and np.array_equal(records_at(buf, np.dtype("<u2"), offsets + 9), channel)
        and np.array_equal(records_at(buf, np.dtype("<u8"), offsets + 15), pairs[:, 0])
    )


@dataclass
class _PendingChunk:
    """A chunk read but not yet queued: its message indexes follow it."""

    position: int  # of the chunk record in the file
    end: int  # of its record (of the last record, for messages outside chunks)
    compression: str
    payload: memoryview
    size: int  # uncompressed
    crc: int  # of the uncompressed records; 0: none written
    indexes: dict[int, bytes] = field(default_factory=dict)
    index_damaged: bool = False
    loose: bool = False  # message records outside any chunk, read as one uncompressed chunk


def _chunk(position: int, content: memoryview, exact: bool = False) -> _PendingChunk:
    """The chunk record at `position`; with `exact`, its records must end where it ends (as
    every writer writes them), not just within it."""
    _, _, uncompressed_size, uncompressed_crc = _CHUNK_HEAD.unpack_from(content, 0)
    compression, p = _string(content, _CHUNK_HEAD.size)
    (n,) = struct.unpack_from("<Q", content, p)
    if p + 8 + n > len(content) or (exact and p + 8 + n != len(content)):
        raise ValueError(f"its {n} bytes of records do not fit the chunk")
    if uncompressed_size > _MAX_CHUNK_BYTES:
        raise ValueError(f"it announces {uncompressed_size} bytes uncompressed")
    return _PendingChunk(
        position,
        position + 9 + len(content),
        compression,
        content[p + 8 : p + 8 + n],
        uncompressed_size,
        uncompressed_crc,
    )


def _add_index(chunk: _PendingChunk, content: memoryview) -> None:
    """One message index of `chunk`; a damaged one (or a channel indexed twice) has the chunk
    walked instead."""
    (channel_id,) = struct.unpack_from("<H", content, 0)
    (n,) = struct.unpack_from("<I", content, 2)
    if 6 + n > len(content) or n % 16 or channel_id in chunk.indexes:
        chunk.index_damaged = True
        return
    chunk.indexes[channel_id] = bytes(content[6 : 6 + n])


@dataclass
class _Queued:
    """A chunk handed to the decompression threads (`work` None: skipped on its indexes)."""

    chunk: _PendingChunk
    work: Future[bytes] | None
    indexes: dict[int, bytes]

    @property
    def where(self) -> str:
        kind = "messages" if self.chunk.loose else "chunk"
        return f"the {kind} at byte {self.chunk.position}"


def _header_record(view: memoryview) -> tuple[str, str, int]:
    """The profile and library of the header record after the magic, and where it ends."""
    if bytes(view[: len(MAGIC)]) != MAGIC:
        raise UnreadableLog("not an MCAP file (no MCAP magic at the start)")
    pos = len(MAGIC)
    if pos + 9 > len(view):
        raise UnreadableLog("not an MCAP file (cut short inside its header)")
    opcode, length = _RECORD_HEAD.unpack_from(view, pos)
    end: int = pos + 9 + length
    if end > len(view):
        raise UnreadableLog("not an MCAP file (cut short inside its header)")
    if opcode != OP_HEADER:
        raise UnreadableLog("not an MCAP file (no header record)")
    try:
        profile, p = _string(view[pos + 9 : end], 0)
        library, _ = _string(view[pos + 9 : end], p)
    except (struct.error, ValueError) as exc:
        raise UnreadableLog(f"the record at byte {pos} (opcode 0x01) is damaged: {exc}") from exc
    return profile, library, end


def read_header(raw: bytes | mmap.mmap) -> tuple[str, str]:
    """The profile and library the file's header record names."""
    profile, library, _ = _header_record(memoryview(raw))
    return profile, library


def _decompressed(queued: _Queued) -> bytes:
    """The bytes of a chunk handed to the decompression threads, or what its work raised.

    The chunk lets go of its future first: a future that raised holds the exception, and the
    exception's traceback the frames that asked for the result. Kept, that cycle would keep
    the mapped file (and its descriptor) open until the garbage collector ran."""
    work, queued.work = queued.work, None
    assert work is not None
    try:
        return work.result()
    finally:
        del work


class _Scanner:
    """One walk over a file's records, for `scan`."""

    def __init__(
        self,
        raw: bytes | mmap.mmap,
        on_chunk: Callable[[ChunkMessages], None],
        progress: Callable[[int, int], None] | None,
        wanted: Callable[[Channel], bool] | None,
        verify: bool,
        salvage: bool,
    ) -> None:
        self.raw = raw
        self.view = memoryview(raw)
        self.size = len(raw)
        self.on_chunk = on_chunk
        self.progress = progress
        self.wanted = wanted
        self.verify = verify
        self.salvage = salvage
        self.result = ScanResult("", "", file_size=self.size)
        self.pending: _PendingChunk | None = None
        # Chunks are decompressed on worker threads (zstandard releases the interpreter lock),
        # a few ahead of the one being read, and handed to `on_chunk` in file order.
        self.pool = ThreadPoolExecutor(max_workers=_DECOMPRESS_THREADS)
        self.ahead: deque[_Queued] = deque()

    def run(self) -> ScanResult:
        try:
            start = self._header()
            if self.salvage:
                self._summary_channels()
            pos = self._walk(start)
            self._finish_chunk(last=True)
            self._drain(0)
            result = self.result
            skipped_to_end = bool(result.skipped) and result.skipped[-1].resumed_at is None
            if not result.complete and not skipped_to_end:
                start_ns = end_ns = None
                if pos + 9 + _CHUNK_HEAD.size <= self.size and self.view[pos] == OP_CHUNK:
                    start_ns, end_ns, _, _ = _CHUNK_HEAD.unpack_from(self.view, pos + 9)
                result.loss = Loss(self.size - pos, start_ns, end_ns)
            if self.progress is not None:
                self.progress(self.size, self.size)
            return result
        finally:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def _header(self) -> int:
        """Read the header record; the offset after it."""
        profile, library, end = _header_record(self.view)
        self.result = ScanResult(profile, library, file_size=self.size)
        return end

    def _walk(self, pos: int) -> int:
        """Read the records from `pos` on; where reading stopped: after the data end, at the
        end of the file, or where a file cut short ends its last complete record."""
        view, size = self.view, self.size
        while pos + 9 <= size:
            opcode, length = _RECORD_HEAD.unpack_from(view, pos)
            end = pos + 9 + length
            if opcode == 0 or end > size:
                what = (
                    f"the record at byte {pos} has opcode 0x00, which no record has"
                    if opcode == 0
                    else f"the record at byte {pos} (opcode 0x{opcode:02x}, {length} bytes) "
                    "runs past the end of the file"
                )
                resume = self._damaged(pos, what, cut_here=True)
                if resume is None:
                    return pos  # a file cut short: it ends here
                pos = resume
                continue
            try:
                self._record(opcode, pos, end)
            except (struct.error, ValueError, OverflowError) as exc:
                what = f"the record at byte {pos} (opcode 0x{opcode:02x}) is damaged: {exc}"
                resume = self._damaged(pos, what, cut_here=False)
                assert resume is not None
                pos = resume
                continue
            pos = end
            if self.progress is not None:
                self.progress(pos, size)
            if opcode == OP_DATA_END:
                self.result.complete = True
                break
        return pos

    def _record(self, opcode: int, pos: int, end: int) -> None:
        """One top-level record that fits the file."""
        content = self.view[pos + 9 : end]
        if opcode == OP_MESSAGE:
            self._loose_message(pos, end)
            return
        if opcode == OP_MESSAGE_INDEX:
            if self.pending is not None and not self.pending.loose:
                _add_index(self.pending, content)
            return
        self._finish_chunk()
        result = self.result
        if opcode == OP_CHUNK:
            self.pending = _chunk(pos, content)
        elif opcode == OP_CHANNEL:
            ch = _channel(content)
            result.channels[ch.id] = ch
        elif opcode == OP_SCHEMA:
            schema = _schema(content)
            result.schemas[schema.id] = schema
        elif opcode == OP_METADATA:
            name, p = _string(content, 0)
            result.metadata[name], _ = _string_map(content, p)
        elif opcode == OP_ATTACHMENT:
            result.attachments.append(_attachment(content))

    def _loose_message(self, pos: int, end: int) -> None:
        """A message outside any chunk: gathered with the ones just before it."""
        pending = self.pending
        if (
            pending is not None
            and pending.loose
            and pending.end == pos
            and pending.size < _LOOSE_RUN_BYTES
        ):
            pending.end = end
            pending.size = end - pending.position
            pending.payload = self.view[pending.position : end]
            return
        self._finish_chunk()
        self.pending = _PendingChunk(pos, end, "", self.view[pos:end], end - pos, 0, loose=True)

    def _damaged(self, pos: int, what: str, cut_here: bool) -> int | None:
        """The record at `pos` cannot be read: where to read on (salvage), or None where the
        file was just cut short (`cut_here`: the record may be the partial last one). Refused
        as damage (not salvage) when the file goes on past it."""
        self._finish_chunk(last=True)  # it may have lost message indexes to the damage
        self._drain(0)  # a damaged chunk before this record is reported first
        resume = self._resync(pos + 1)
        footer = self._has_footer()
        if resume is None and not footer and cut_here:
            return None
        if not self.salvage:
            after = (
                f"a readable record follows at byte {resume}"
                if resume is not None
                else "the file ends with its footer"
                if footer
                else "nothing readable follows"
            )
            raise UnreadableLog(f"{what}; {after} (--salvage reads on past it)")
        end = self.size if resume is None else resume
        self._skip(Skip(pos, end - pos, what, resume))
        return end

    def _resync(self, start: int) -> int | None:
        """The first offset from `start` on where a chunk or a metadata record reads whole: a
        chunk that decompresses to its announced size with its CRC-32 (or, without one, into
        records that parse), a metadata record whose strings fill it exactly."""
        for match in _RESYNC_OPCODES.finditer(self.raw, start):
            if self._readable_at(match.start()):
                return match.start()
        return None

    def _readable_at(self, pos: int) -> bool:
        if pos + 9 > self.size:
            return False
        opcode, length = _RECORD_HEAD.unpack_from(self.view, pos)
        if pos + 9 + length > self.size:
            return False
        content = self.view[pos + 9 : pos + 9 + length]
        try:
            if opcode == OP_METADATA:
                _, p = _string(content, 0)
                _, p = _string_map(content, p)
                return p == len(content)
            chunk = _chunk(pos, content, exact=True)
            data = _decompress(chunk.compression, chunk.payload, chunk.size, chunk.crc)
            if not chunk.crc:
                _walk_chunk(data, {}, {})
        except (UnreadableLog, _DamagedChunk, struct.error, ValueError, OverflowError):
            return False
        return True

    def _summary_channels(self) -> None:
        """The schemas and channels a finished file's summary section repeats: a salvaging
        read needs them when the chunk that first had them is damaged. A summary that cannot
        be read gives none."""
        if not self._has_footer():
            return
        footer = self.size - len(MAGIC) - 9 - _FOOTER_LENGTH
        (pos,) = struct.unpack_from("<Q", self.view, footer + 9)
        if pos < len(MAGIC):
            return  # no summary section
        result = self.result
        try:
            while pos + 9 <= footer:
                opcode, length = _RECORD_HEAD.unpack_from(self.view, pos)
                end = pos + 9 + length
                if end > footer:
                    return
                if opcode == OP_SCHEMA:
                    schema = _schema(self.view[pos + 9 : end])
                    result.schemas.setdefault(schema.id, schema)
                elif opcode == OP_CHANNEL:
                    channel = _channel(self.view[pos + 9 : end])
                    result.channels.setdefault(channel.id, channel)
                pos = end
        except (struct.error, ValueError, OverflowError):
            return

    def _has_footer(self) -> bool:
        """Whether the file ends with a footer record and the magic: a finished file."""
        at = self.size - len(MAGIC) - 9 - _FOOTER_LENGTH
        if at < len(MAGIC) or bytes(self.view[self.size - len(MAGIC) :]) != MAGIC:
            return False
        opcode, length = _RECORD_HEAD.unpack_from(self.view, at)
        return bool(opcode == OP_FOOTER and length == _FOOTER_LENGTH)

    def _finish_chunk(self, last: bool = False) -> None:
        """Queue the pending chunk. The `last` one of a cut file (or before damage) may have
        lost some of its message indexes, so it is never skipped on what they say; nor is one
        with a damaged message index, which is walked instead."""
        if self.pending is None:
            return
        chunk, self.pending = self.pending, None
        channels = self.result.channels
        indexes = {} if chunk.index_damaged else chunk.indexes
        wanted = self.wanted
        skip = (
            not last
            and wanted is not None
            and bool(indexes)
            and all(ch in channels and not wanted(channels[ch]) for ch in indexes)
        )
        work = (
            None
            if skip
            else self.pool.submit(
                _decompress,
                chunk.compression,
                chunk.payload,
                chunk.size,
                chunk.crc if self.verify else 0,
            )
        )
        self.ahead.append(_Queued(chunk, work, indexes))
        self._drain(_DECOMPRESS_AHEAD)

    def _drain(self, keep: int) -> None:
        """Hand the queued chunks but the last `keep` to `on_chunk`."""
        result = self.result
        while len(self.ahead) > keep:
            queued = self.ahead.popleft()
            if queued.work is None:
                counts = {ch: len(index) // 16 for ch, index in queued.indexes.items()}
                nothing = np.zeros(0, dtype=np.uint8)
                self.on_chunk(ChunkMessages(nothing, {}, result.channels, result.schemas, counts))
                continue
            try:
                data = _decompressed(queued)
                by_channel = (
                    _from_indexes(data, queued.indexes, result.channels, result.schemas)
                    if queued.indexes
                    else _walk_chunk(data, result.channels, result.schemas)
                )
            except UnreadableLog as exc:
                self._damaged_chunk(queued, f"{queued.where}: {exc}", exc)
                continue
            except (_DamagedChunk, struct.error, ValueError, OverflowError) as exc:
                self._damaged_chunk(queued, f"{queued.where} is damaged: {exc}", exc)
                continue
            counts = {ch: int(entry[0].size) for ch, entry in by_channel.items()}
            self.on_chunk(
                ChunkMessages(
                    np.frombuffer(data, dtype=np.uint8),
                    by_channel,
                    result.channels,
                    result.schemas,
                    counts,
                )
            )

    def _damaged_chunk(self, queued: _Queued, what: str, cause: Exception) -> None:
        """A chunk whose records cannot be read: refused, or (salvage) skipped whole."""
        if not self.salvage:
            raise UnreadableLog(f"{what} (--salvage skips it)") from cause
        chunk = queued.chunk
        self._skip(Skip(chunk.position, chunk.end - chunk.position, what, chunk.end))

    def _skip(self, skip: Skip) -> None:
        """Note damage read past; damage right after the last is the same stretch."""
        skipped = self.result.skipped
        last = skipped[-1] if skipped else None
        if last is not None and last.resumed_at == skip.offset:
            skipped.pop()
            skip = Skip(
                last.offset, last.bytes_skipped + skip.bytes_skipped, last.what, skip.resumed_at
            )
        skipped.append(skip)


def scan(
    raw: bytes | mmap.mmap,
    on_chunk: Callable[[ChunkMessages], None],
    progress: Callable[[int, int], None] | None = None,
    wanted: Callable[[Channel], bool] | None = None,
    verify: bool = False,
    salvage: bool = False,
) -> ScanResult:
    """Walk `raw` (the whole file, read or mapped), calling `on_chunk` for each complete chunk.

    With `wanted`, a chunk whose message indexes name only known channels that are not wanted
    is not decompressed: `on_chunk` gets its message counts and no messages. The run log
    writes the Foxglove poses in chunks of their own, so the analysis skips most of their bytes.
    With `verify`, each chunk decompressed is checked against the CRC-32 in its header (a
    third more time on a long log). With `salvage`, damage is read past rather than refused:
    a damaged chunk is left out, a damaged record skipped up to the next readable chunk or
    metadata record, each noted in `ScanResult.skipped`.
    """
    return _Scanner(raw, on_chunk, progress, wanted, verify, salvage).run()


MESSAGE_HEAD = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel_id", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)
"""A message record up to its data."""


def message_heads(chunk: ChunkMessages) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every message of `chunk` in the order of the file: its record's head (`MESSAGE_HEAD`),
    and where its data starts and ends in `chunk.data`."""
    entries = list(chunk.by_channel.values())
    if not entries:
        empty = np.zeros(0, dtype=np.int64)
        return np.zeros(0, dtype=MESSAGE_HEAD), empty, empty
    starts = np.concatenate([entry[1] for entry in entries])
    ends = np.concatenate([entry[2] for entry in entries])
    order = np.argsort(starts, kind="stable")
    starts, ends = starts[order], ends[order]
    return records_at(chunk.data, MESSAGE_HEAD, starts - _MESSAGE_DATA_START), starts, ends


def message_slices(chunk: ChunkMessages, channel_id: int) -> Iterator[bytes]:
    """Each message's data on one channel, as bytes (the slow path, for small channels)."""
    entry = chunk.by_channel.get(channel_id)
    if entry is None:
        return
    data = chunk.data
    for start, end in zip(entry[1].tolist(), entry[2].tolist(), strict=True):
        yield data[start:end].tobytes()

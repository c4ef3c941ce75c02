"""A linear scan of an MCAP file's data section that survives a file cut short.

It walks the top-level records from the start (it never needs the summary section, which a
crashed writer never wrote), decompresses each chunk once, and finds each channel's messages
through the message index records that follow the chunk, so message data is sliced out with
numpy rather than record by record. A chunk without its message indexes (the last one of a cut
file) is walked record by record instead, and so are message records outside any chunk (a file
written without chunking), in runs of a few megabytes. Whatever follows the last complete
record is counted as lost, with the time span the partial chunk's header announced if that
much was written.

A damaged file is refused as `UnreadableLog` naming the byte offset and what is wrong, never
with an index or struct error: message indexes are used only when they tile their chunk exactly
(each message once, at a message record of the indexed channel and time), else the chunk is
walked, and a chunk whose records do not fill it, or a record that cannot be parsed, is damaged.
"""

from __future__ import annotations

import mmap
import os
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


@dataclass(frozen=True, slots=True)
class Loss:
    """What a cut-short file lost after its last complete record."""

    bytes_lost: int
    start_ns: int | None  # the partial chunk's announced message times, when readable
    end_ns: int | None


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
    complete: bool = False  # the footer was reached
    loss: Loss | None = None
    file_size: int = 0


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
    return Channel(channel_id, topic, encoding, schema_id)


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
    compression: str
    payload: memoryview
    size: int  # uncompressed
    crc: int  # of the uncompressed records; 0: none written
    indexes: dict[int, bytes] = field(default_factory=dict)
    index_damaged: bool = False
    loose: bool = False  # message records outside any chunk, read as one uncompressed chunk


def _chunk(position: int, content: memoryview) -> _PendingChunk:
    _, _, uncompressed_size, uncompressed_crc = _CHUNK_HEAD.unpack_from(content, 0)
    compression, p = _string(content, _CHUNK_HEAD.size)
    (n,) = struct.unpack_from("<Q", content, p)
    if p + 8 + n > len(content):
        raise ValueError(f"its {n} bytes of records run past the end of the chunk")
    if uncompressed_size > _MAX_CHUNK_BYTES:
        raise ValueError(f"it announces {uncompressed_size} bytes uncompressed")
    return _PendingChunk(
        position, compression, content[p + 8 : p + 8 + n], uncompressed_size, uncompressed_crc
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


def scan(
    raw: bytes | mmap.mmap,
    on_chunk: Callable[[ChunkMessages], None],
    progress: Callable[[int, int], None] | None = None,
    wanted: Callable[[Channel], bool] | None = None,
    verify: bool = False,
) -> ScanResult:
    """Walk `raw` (the whole file, read or mapped), calling `on_chunk` for each complete chunk.

    With `wanted`, a chunk whose message indexes name only known channels that are not wanted
    is not decompressed: `on_chunk` gets its message counts and no messages. The run log
    writes the Foxglove poses in chunks of their own, so the analysis skips most of their bytes.
    With `verify`, each chunk decompressed is checked against the CRC-32 in its header (a
    third more time on a long log).
    """
    view = memoryview(raw)
    if bytes(view[: len(MAGIC)]) != MAGIC:
        raise UnreadableLog("not an MCAP file (no MCAP magic at the start)")
    size = len(raw)
    pos = len(MAGIC)
    result: ScanResult | None = None
    pending: _PendingChunk | None = None
    nothing = np.zeros(0, dtype=np.uint8)
    # Chunks are decompressed on worker threads (zstandard releases the interpreter lock), a
    # few ahead of the one being read, and handed to `on_chunk` in file order.
    pool = ThreadPoolExecutor(max_workers=_DECOMPRESS_THREADS)
    ahead: deque[tuple[str, Future[bytes] | None, dict[int, bytes]]] = deque()

    def finish_chunk(last: bool = False) -> None:
        """Queue the pending chunk. The `last` one of a cut file may have lost some of its
        message indexes, so it is never skipped on what they say; nor is one with a damaged
        message index, which is walked instead."""
        nonlocal pending
        if pending is None:
            return
        chunk, pending = pending, None
        assert result is not None
        channels = result.channels
        indexes = {} if chunk.index_damaged else chunk.indexes
        skip = (
            not last
            and wanted is not None
            and bool(indexes)
            and all(ch in channels and not wanted(channels[ch]) for ch in indexes)
        )
        work = (
            None
            if skip
            else pool.submit(
                _decompress,
                chunk.compression,
                chunk.payload,
                chunk.size,
                chunk.crc if verify else 0,
            )
        )
        where = f"the {'messages' if chunk.loose else 'chunk'} at byte {chunk.position}"
        ahead.append((where, work, indexes))
        drain(_DECOMPRESS_AHEAD)

    def drain(keep: int) -> None:
        assert result is not None
        channels = result.channels
        while len(ahead) > keep:
            where, work, indexes = ahead.popleft()
            if work is None:
                counts = {ch: len(index) // 16 for ch, index in indexes.items()}
                on_chunk(ChunkMessages(nothing, {}, channels, result.schemas, counts))
                continue
            try:
                data = work.result()
                by_channel = (
                    _from_indexes(data, indexes, channels, result.schemas)
                    if indexes
                    else _walk_chunk(data, channels, result.schemas)
                )
            except UnreadableLog as exc:
                raise UnreadableLog(f"{where}: {exc}") from exc
            except (_DamagedChunk, struct.error, ValueError, OverflowError) as exc:
                raise UnreadableLog(f"{where} is damaged: {exc}") from exc
            counts = {ch: int(entry[0].size) for ch, entry in by_channel.items()}
            on_chunk(
                ChunkMessages(
                    np.frombuffer(data, dtype=np.uint8),
                    by_channel,
                    channels,
                    result.schemas,
                    counts,
                )
            )

    try:
        while True:
            if pos + 9 > size:
                break
            opcode, length = _RECORD_HEAD.unpack_from(view, pos)
            content_start = pos + 9
            content_end = content_start + length
            if content_end > size:
                break
            content = view[content_start:content_end]
            if opcode == OP_MESSAGE and result is not None:
                # A message outside any chunk: gathered with the ones just before it.
                if (
                    pending is not None
                    and pending.loose
                    and pending.position + pending.size == pos
                    and pending.size < _LOOSE_RUN_BYTES
                ):
                    pending.size = content_end - pending.position
                    pending.payload = view[pending.position : content_end]
                else:
                    finish_chunk()
                    pending = _PendingChunk(
                        pos, "", view[pos:content_end], content_end - pos, 0, loose=True
                    )
                pos = content_end
                if progress is not None:
                    progress(pos, size)
                continue
            if result is not None and opcode != OP_MESSAGE_INDEX:
                finish_chunk()
            try:
                if result is None:
                    if opcode != OP_HEADER:
                        raise UnreadableLog("not an MCAP file (no header record)")
                    profile, p = _string(content, 0)
                    library, _ = _string(content, p)
                    result = ScanResult(profile, library, file_size=size)
                elif opcode == OP_CHUNK:
                    pending = _chunk(pos, content)
                elif opcode == OP_MESSAGE_INDEX:
                    if pending is not None and not pending.loose:
                        _add_index(pending, content)
                elif opcode == OP_CHANNEL:
                    ch = _channel(content)
                    result.channels[ch.id] = ch
                elif opcode == OP_SCHEMA:
                    schema = _schema(content)
                    result.schemas[schema.id] = schema
                elif opcode == OP_METADATA:
                    name, p = _string(content, 0)
                    result.metadata[name], _ = _string_map(content, p)
                elif opcode == OP_DATA_END:
                    result.complete = True
                    pos = content_end
                    break
            except (struct.error, ValueError, OverflowError) as exc:
                raise UnreadableLog(
                    f"the record at byte {pos} (opcode 0x{opcode:02x}) is damaged: {exc}"
                ) from exc
            pos = content_end
            if progress is not None:
                progress(pos, size)
        if result is None:
            raise UnreadableLog("not an MCAP file (cut short inside its header)")
        finish_chunk(last=True)
        drain(0)
        if not result.complete:
            start_ns = end_ns = None
            if pos + 9 + _CHUNK_HEAD.size <= size and view[pos] == OP_CHUNK:
                start_ns, end_ns, _, _ = _CHUNK_HEAD.unpack_from(view, pos + 9)
            result.loss = Loss(size - pos, start_ns, end_ns)
        if progress is not None:
            progress(size, size)
        return result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def message_slices(chunk: ChunkMessages, channel_id: int) -> Iterator[bytes]:
    """Each message's data on one channel, as bytes (the slow path, for small channels)."""
    entry = chunk.by_channel.get(channel_id)
    if entry is None:
        return
    data = chunk.data
    for start, end in zip(entry[1].tolist(), entry[2].tolist(), strict=True):
        yield data[start:end].tobytes()

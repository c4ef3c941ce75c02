"""Damage done to a good run log, the way a disk or a copy does it, for the tests of reading
past it and recovering from it."""

from __future__ import annotations

import struct
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_METADATA = 0x0C
ZEROED_BYTES = 4000


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of each top-level MCAP record."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((opcode, pos, pos + 9 + length))
        pos += 9 + length
    return out


def zero_the_middle(good: Path, bad: Path) -> int:
    """`good` with ZEROED_BYTES zeroed from the first message index at or after its middle,
    written to `bad`: the offset where the zeros start, a record's start."""
    data = bytearray(good.read_bytes())
    start = next(
        start
        for opcode, start, _ in records(bytes(data))
        if opcode == OP_MESSAGE_INDEX and start >= len(data) // 2
    )
    data[start : start + ZEROED_BYTES] = bytes(ZEROED_BYTES)
    bad.write_bytes(bytes(data))
    return start


def first_chunk_after(good: Path, offset: int) -> int:
    """Where the first chunk at or after `offset` starts, from the good file's chunk index."""
    with good.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return min(
        c.chunk_start_offset for c in summary.chunk_indexes if c.chunk_start_offset >= offset
    )


def log_times_in_chunks(good: Path, topic: str, first: int, end: int) -> list[int]:
    """The log times of `topic`'s messages in the good file's chunks that start in
    [first, end), read by the mcap library."""
    with good.open("rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        ids = {i for i, channel in summary.channels.items() if channel.topic == topic}
        times = []
        for index in summary.chunk_indexes:
            if first <= index.chunk_start_offset < end:
                f.seek(index.chunk_start_offset)
                chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
                assert isinstance(chunk, Chunk)
                times += [
                    r.log_time
                    for r in breakup_chunk(chunk)
                    if isinstance(r, Message) and r.channel_id in ids
                ]
    return times


def cut_before_the_summary_record(good: Path, cut: Path) -> Path:
    """`good` cut where its writer would have gone on with the run's summary record, the data
    end, the summary and the footer: a file like the one a killed writer leaves."""
    data = good.read_bytes()
    summary = next(
        start
        for opcode, start, _ in records(data)
        if opcode == OP_METADATA and data[start + 13 : start + 13 + 13] == b"afsmc.summary"
    )
    cut.write_bytes(data[:summary])
    return cut

"""A damaged run log gives a result or one line naming the file and what is wrong (exit 2),
never a traceback; with --salvage, what can be read past the damage."""

from __future__ import annotations

import random
import struct
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from afsmc_hil.runlog import TOPIC_CONTROLLER, RunLogWriter
from tests.helpers.analyze_cli import analyze
from tests.helpers.log_damage import (
    OP_CHUNK,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    ZEROED_BYTES,
    first_chunk_after,
    log_times_in_chunks,
    records,
    zero_the_middle,
)
from tests.helpers.synthetic_logs import OFFSET_NS, RUN_INFO, cycle
from tools.analyze.run_log import read_run_log


def _metadata_record(data: bytes, name: bytes) -> int:
    """The start of the metadata record called `name`."""
    return next(
        start
        for opcode, start, _ in records(data)
        if opcode == OP_METADATA and data[start + 13 : start + 13 + len(name)] == name
    )


def _one_line_error(err: str, path: Path) -> str:
    lines = [line for line in err.splitlines() if "incomplete file" not in line]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"afsmc-analyze: {path}: "), err
    return lines[0]


def test_a_damaged_message_index_offset_is_read_by_walking_its_chunk(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    data = bytearray(Path(short_afsmc["log"]).read_bytes())
    index = next(start for opcode, start, _ in records(bytes(data)) if opcode == OP_MESSAGE_INDEX)
    # The first entry's offset: after the record head, channel id, length and log time.
    offset_at = index + 9 + 2 + 4 + 8
    data[offset_at : offset_at + 8] = struct.pack("<Q", 1 << 40)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    whole = read_run_log(Path(short_afsmc["log"]), topics=(TOPIC_CONTROLLER,))
    read = read_run_log(bad, topics=(TOPIC_CONTROLLER,))
    for name in ("cycle", "t_s", "torque_left_nm"):
        np.testing.assert_array_equal(
            read.columns(TOPIC_CONTROLLER)[name], whole.columns(TOPIC_CONTROLLER)[name]
        )
    code, _, err = analyze("check", str(bad), "--max-peak-torque-nm", "1")
    assert code == 0, err


def test_metadata_that_is_not_json_is_refused_naming_the_file_and_the_record(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    data = bytearray(Path(short_afsmc["log"]).read_bytes())
    start = _metadata_record(bytes(data), b"afsmc.config")
    value = bytes(data).index(b'{"', start)
    data[value] = ord("x")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    code, _, err = analyze("info", str(bad))
    assert code == 2
    assert "afsmc.config" in _one_line_error(err, bad)


def test_a_record_whose_text_is_not_utf8_is_refused_naming_its_offset(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    data = bytearray(Path(short_afsmc["log"]).read_bytes())
    start = _metadata_record(bytes(data), b"afsmc.run")
    data[start + 13] = 0xFF  # the first byte of the record's name
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    code, _, err = analyze("info", str(bad))
    assert code == 2
    assert f"record at byte {start}" in _one_line_error(err, bad)


def _mutations(data: bytes, count: int, seed: int) -> list[bytes]:
    """Random damage: single bit flips, a few random bytes, or a cut."""
    rng = random.Random(seed)
    out = []
    for _ in range(count):
        b = bytearray(data)
        kind = rng.choice(("flip", "flip", "bytes", "cut"))
        if kind == "flip":
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        elif kind == "bytes":
            for _ in range(rng.randint(2, 10)):
                b[rng.randrange(len(b))] = rng.randrange(256)
        else:
            del b[rng.randrange(8, len(b)) :]
        out.append(bytes(b))
    return out


def _assert_result_or_one_line(argv: list[str], path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a damaged torque may overflow its square
        code, out, err = analyze(*argv)
    if code == 0 or (code == 1 and argv[0] == "check" and out):
        return  # a result (a failed bound is one)
    assert code in (1, 2), (argv, code, err)
    _one_line_error(err, path)


@pytest.mark.parametrize("seed", [1, 2])
def test_every_command_on_a_damaged_log_gives_a_result_or_one_line(
    short_afsmc: dict[str, Any], tmp_path: Path, seed: int
) -> None:
    data = Path(short_afsmc["log"]).read_bytes()
    for i, damaged in enumerate(_mutations(data, 40, seed)):
        path = tmp_path / f"damaged-{i}.mcap"
        path.write_bytes(damaged)
        for argv in (
            ["info", str(path)],
            ["check", str(path), "--max-peak-torque-nm", "1", "--allow-fault"],
            ["export", str(path), "--candump", str(tmp_path / "frames.log")],
            ["export", str(path), "--csv", str(tmp_path / "csv")],
        ):
            _assert_result_or_one_line(argv, path)
    for i, damaged in enumerate(_mutations(data, 1, seed + 100)):
        path = tmp_path / f"report-{i}.mcap"
        path.write_bytes(damaged)
        _assert_result_or_one_line(["report", str(path), "--out", str(tmp_path / "r")], path)
        _assert_result_or_one_line(
            ["compare", str(path), short_afsmc["log"], "--out", str(tmp_path / "c")], path
        )


def test_a_chunk_whose_records_do_not_match_its_crc_is_refused(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    """A damaged byte inside a chunk that still decompresses and parses would be read as
    written; the CRC-32 the writer puts in each chunk's header catches it."""
    data = bytearray(Path(short_afsmc["log"]).read_bytes())
    chunks = [start for opcode, start, _ in records(bytes(data)) if opcode == OP_CHUNK]
    assert chunks
    for start in chunks:
        crc_at = start + 9 + 24  # after the record head and start time, end time, size
        (crc,) = struct.unpack_from("<I", data, crc_at)
        assert crc != 0  # the writer checks its chunks
        struct.pack_into("<I", data, crc_at, crc ^ 0x00010000)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    code, _, err = analyze("check", str(bad), "--max-peak-torque-nm", "1")
    assert code == 2
    assert "CRC-32" in _one_line_error(err, bad)


def test_cycle_times_that_go_back_are_refused_naming_the_two_times(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    writer = RunLogWriter(
        bad, epoch_offset_ns=OFFSET_NS, run_info=RUN_INFO, config={}, internal_names=()
    )
    for k, t_s in enumerate((0.0, 0.005, 0.0025)):
        writer.write_cycle(cycle(k)._replace(t_s=t_s))
    writer.close(None)
    code, _, err = analyze("report", str(bad), "--out", str(tmp_path / "r"))
    assert code == 2
    assert "(t_s 0.005 then 0.0025)" in _one_line_error(err, bad)


# Zeros over the middle of a log (a bad disk block, a copy gone wrong) are damage in a file that
# goes on past them, not the end of a file cut short: every command that reads a log refuses it
# naming the offset, and reads on past it with --salvage.

_READING_COMMANDS = {
    "info": [],
    "report": ["--out", "{tmp}/r"],
    "export": ["--csv", "{tmp}/csv"],
    "check": ["--max-peak-torque-nm", "1", "--allow-fault"],
}


def _argv(command: str, path: Path, tmp_path: Path, *extra: str) -> list[str]:
    rest = [arg.format(tmp=tmp_path) for arg in _READING_COMMANDS[command]]
    return [command, str(path), *rest, *extra]


@pytest.mark.parametrize("command", sorted(_READING_COMMANDS))
def test_zeros_in_the_middle_of_a_log_are_refused_naming_their_offset(
    short_afsmc: dict[str, Any], tmp_path: Path, command: str
) -> None:
    good = Path(short_afsmc["log"])
    bad = tmp_path / "zeroed.mcap"
    start = zero_the_middle(good, bad)
    resume = first_chunk_after(good, start + ZEROED_BYTES)
    code, _, err = analyze(*_argv(command, bad, tmp_path))
    assert code == 2, err
    assert _one_line_error(err, bad) == (
        f"afsmc-analyze: {bad}: the record at byte {start} has opcode 0x00, which no record has; "
        f"a readable record follows at byte {resume} (--salvage reads on past it)"
    )
    assert "incomplete file" not in err


def test_zeros_over_the_very_middle_are_refused_whatever_record_they_hit(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    data = bytearray(Path(short_afsmc["log"]).read_bytes())
    middle = len(data) // 2
    data[middle : middle + ZEROED_BYTES] = bytes(ZEROED_BYTES)
    bad = tmp_path / "zeroed.mcap"
    bad.write_bytes(bytes(data))
    # the record the zeros start in, or (zeros that parse as a message index) the next one
    hit = [start for _, start, end in records(bytes(data)) if end > middle][:2]
    for command in _READING_COMMANDS:
        code, _, err = analyze(*_argv(command, bad, tmp_path))
        assert code == 2, (command, err)
        line = _one_line_error(err, bad)
        assert any(f" at byte {start}" in line for start in hit), line
        code, _, err = analyze(*_argv(command, bad, tmp_path, "--salvage"))
        assert code == 0, (command, err)


@pytest.mark.parametrize("command", sorted(_READING_COMMANDS))
def test_salvage_reads_on_past_zeros_in_the_middle_saying_what_it_skipped(
    short_afsmc: dict[str, Any], tmp_path: Path, command: str
) -> None:
    good = Path(short_afsmc["log"])
    bad = tmp_path / "zeroed.mcap"
    start = zero_the_middle(good, bad)
    resume = first_chunk_after(good, start + ZEROED_BYTES)
    code, _, err = analyze(*_argv(command, bad, tmp_path, "--salvage"))
    assert code == 0, err
    warning = (
        f"{bad}: damaged, read with --salvage: the record at byte {start} has opcode 0x00, "
        f"which no record has: {resume - start} bytes skipped, read on from byte {resume}"
    )
    assert err.splitlines() == [warning]


def test_salvage_reads_every_message_of_the_chunks_after_the_damage(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    good = Path(short_afsmc["log"])
    bad = tmp_path / "zeroed.mcap"
    start = zero_the_middle(good, bad)
    resume = first_chunk_after(good, start + ZEROED_BYTES)
    whole = read_run_log(good, topics=(TOPIC_CONTROLLER,)).columns(TOPIC_CONTROLLER)
    salvaged = read_run_log(bad, topics=(TOPIC_CONTROLLER,), salvage=True)
    lost_times = log_times_in_chunks(good, TOPIC_CONTROLLER, start, resume)
    lost = np.isin(whole["log_time_ns"], lost_times)
    assert 0 < len(lost_times) == np.count_nonzero(lost) < lost.size // 2
    kept = salvaged.columns(TOPIC_CONTROLLER)
    for name in ("log_time_ns", "cycle", "torque_left_nm"):
        np.testing.assert_array_equal(kept[name], whole[name][~lost])
    assert kept["cycle"][-1] == whole["cycle"][-1]  # the second half is read to its end
    assert not salvaged.complete
    assert [(s.offset, s.resumed_at) for s in salvaged.skipped] == [(start, resume)]


def test_salvage_skips_a_chunk_that_does_not_decompress(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    data = bytearray(Path(short_afsmc["log"]).read_bytes())
    _, chunk, end = next(
        r for r in records(bytes(data)) if r[0] == OP_CHUNK and r[1] > len(data) // 2
    )
    data[end - 40 : end - 8] = bytes(32)  # inside the compressed payload
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    code, _, err = analyze("info", str(bad))
    assert code == 2 and f"the chunk at byte {chunk}: it does not decompress" in err
    code, _, err = analyze("info", str(bad), "--salvage")
    assert code == 0
    assert err.startswith(f"{bad}: damaged, read with --salvage: the chunk at byte {chunk}: ")
    assert f": {end - chunk} bytes skipped, read on from byte {end}" in err


def test_a_salvaged_log_still_fails_check_as_incomplete(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    bad = tmp_path / "zeroed.mcap"
    zero_the_middle(Path(short_afsmc["log"]), bad)
    code, out, _ = analyze("check", str(bad), "--max-peak-torque-nm", "1", "--salvage")
    assert code == 1 and "FAIL complete = no" in out


def test_damage_after_the_last_chunk_of_a_finished_file_is_not_a_cut(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    """No chunk follows the run's summary record, but the footer does: the file was finished,
    so a summary record that cannot be read is damage, not where the writer stopped."""
    data = bytearray(Path(short_afsmc["log"]).read_bytes())
    start = _metadata_record(bytes(data), b"afsmc.summary")
    data[start : start + 100] = bytes(100)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    code, _, err = analyze("info", str(bad))
    assert code == 2
    assert _one_line_error(err, bad) == (
        f"afsmc-analyze: {bad}: the record at byte {start} has opcode 0x00, which no record has; "
        "the file ends with its footer (--salvage reads on past it)"
    )
    code, out, err = analyze("info", str(bad), "--salvage")
    assert code == 0
    assert "nothing readable after it" in err
    assert "ended:       no summary record" in out
    counts = read_run_log(Path(short_afsmc["log"])).message_counts
    assert read_run_log(bad, salvage=True).message_counts == counts


@pytest.mark.parametrize("command", sorted(_READING_COMMANDS))
def test_a_log_cut_short_is_still_read_with_a_warning(
    short_afsmc: dict[str, Any], tmp_path: Path, command: str
) -> None:
    data = Path(short_afsmc["log"]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2 + ZEROED_BYTES])
    code, _, err = analyze(*_argv(command, cut, tmp_path))
    assert code == 0, err
    assert err.startswith(f"{cut}: incomplete file, read up to its last complete record; ")
    assert "damaged" not in err


def test_salvage_takes_the_channels_from_the_summary_when_their_chunk_is_damaged(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    """The first chunk holds every schema and channel record; in a finished file the summary
    section repeats them, so the chunks after a damaged first one are still read."""
    good = Path(short_afsmc["log"])
    data = bytearray(good.read_bytes())
    _, first, end = next(r for r in records(bytes(data)) if r[0] == OP_CHUNK)
    data[first + 100 : first + 140] = bytes(40)  # inside its compressed payload
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    whole = read_run_log(good)
    salvaged = read_run_log(bad, salvage=True)
    assert [(s.offset, s.resumed_at) for s in salvaged.skipped] == [(first, end)]
    for topic, count in whole.message_counts.items():
        lost = log_times_in_chunks(good, topic, first, end)
        assert salvaged.message_counts[topic] == count - len(lost)
    assert salvaged.message_counts[TOPIC_CONTROLLER] == whole.message_counts[TOPIC_CONTROLLER] > 0
    np.testing.assert_array_equal(
        salvaged.columns(TOPIC_CONTROLLER)["cycle"], whole.columns(TOPIC_CONTROLLER)["cycle"]
    )

from __future__ import annotations

import gc
import json
import struct
from pathlib import Path
from typing import Any

import numpy as np

from afsmc_hil.runlog import TOPIC_CONTROLLER
from tests.helpers.analyze_cli import analyze
from tests.helpers.descriptors import descriptors_of
from tools.analyze.run_log import read_run_log


def test_a_truncated_log_is_read_up_to_its_last_chunk_and_the_loss_reported(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    data = Path(short_afsmc["log"]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    code, out, err = analyze("report", str(cut), "--out", str(tmp_path / "r"), "--json")
    assert code == 0
    assert "incomplete file" in err and "bytes lost" in err and " s of messages" in err
    record = json.loads(out)
    assert record["complete"] is False
    assert 0 < record["timing"]["cycles"] < short_afsmc["timing"]["cycles"]


def test_a_file_that_is_not_mcap_is_refused_in_one_line_with_exit_2(tmp_path: Path) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("not a log\n")
    code, _, err = analyze("info", str(path))
    assert code == 2 and err.count("\n") == 1 and "not an MCAP file" in err


def test_an_mcap_file_from_another_project_is_refused_with_exit_2(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="other")
        w.finish()  # type: ignore[no-untyped-call]
    code, _, err = analyze("info", str(path))
    assert code == 2 and "not an afsmc-hil run log" in err


def test_a_missing_file_is_refused_with_exit_2(tmp_path: Path) -> None:
    code, _, err = analyze("info", str(tmp_path / "absent.mcap"))
    assert code == 2 and "absent.mcap" in err


def _records(data: bytes) -> list[tuple[int, int]]:
    """(opcode, end offset) of each top-level MCAP record."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        pos += 9 + length
        out.append((opcode, pos))
    return out


def test_a_file_cut_inside_the_last_chunks_message_indexes_loses_none_of_its_messages(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    # The indexes that made it name only some channels: the chunk is read, not skipped.
    data = Path(short_afsmc["log"]).read_bytes()
    records = _records(data)
    last_chunk = max(i for i, (opcode, _) in enumerate(records) if opcode == 0x06)
    assert records[last_chunk + 1][0] == 0x07  # a message index follows it
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: records[last_chunk + 1][1]])
    whole = read_run_log(Path(short_afsmc["log"]), topics=(TOPIC_CONTROLLER,))
    read = read_run_log(cut, topics=(TOPIC_CONTROLLER,))
    assert not read.complete
    np.testing.assert_array_equal(
        read.columns(TOPIC_CONTROLLER)["cycle"], whole.columns(TOPIC_CONTROLLER)["cycle"]
    )


def _first_chunk_damaged(log: str, tmp_path: Path) -> Path:
    """A copy of `log` whose first chunk's compressed payload does not decompress."""
    data = bytearray(Path(log).read_bytes())
    chunk_end = next(end for opcode, end in _records(bytes(data)) if opcode == 0x06)
    data[chunk_end - 40 : chunk_end - 8] = bytes(32)  # inside the compressed payload
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    return bad


def test_a_chunk_that_does_not_decompress_is_refused_in_one_line_with_exit_2(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    bad = _first_chunk_damaged(short_afsmc["log"], tmp_path)
    code, _, err = analyze("info", str(bad))
    assert code == 2 and err.count("\n") == 1 and "does not decompress" in err, err


def test_a_log_refused_for_a_chunk_that_does_not_decompress_is_let_go_of_with_the_error(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    """The mapped file is closed when the error is handled, not when the garbage collector
    next runs: a process that reads many logs (a notebook, a script) keeps none it refused."""
    bad = _first_chunk_damaged(short_afsmc["log"], tmp_path)
    gc.disable()
    try:
        code, _, _ = analyze("info", str(bad))
        still_open = descriptors_of(bad)
    finally:
        gc.enable()
    assert code == 2
    assert still_open == 0

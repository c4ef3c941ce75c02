"""The progress bar on a terminal leaves the lines after it readable."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Any

from tests.helpers.log_damage import OP_CHUNK, records
from tools.analyze_cli import main as analyze_main


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _shown_lines(written: str) -> list[str]:
    """The lines a terminal shows: what follows the last carriage return of each."""
    return [line.rsplit("\r", 1)[-1] for line in written.rstrip("\n").split("\n")]


def test_an_error_while_reading_starts_a_line_of_its_own_after_the_bar(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    data = bytearray(Path(short_afsmc["log"]).read_bytes())
    chunks = [end for opcode, _, end in records(bytes(data)) if opcode == OP_CHUNK]
    middle = chunks[len(chunks) // 2]
    data[middle - 40 : middle - 8] = bytes(32)  # its compressed payload, half-way through
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    terminal = _Terminal()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(terminal):
        code = analyze_main(["check", str(bad), "--max-settle-s", "2"])
    assert code == 2
    shown = _shown_lines(terminal.getvalue())
    assert shown[0].startswith("reading bad.mcap [")
    assert shown[-1].startswith(f"afsmc-analyze: {bad}: the chunk at byte "), shown

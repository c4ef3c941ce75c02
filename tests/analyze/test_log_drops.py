"""Cycles the log dropped (its writer process fell behind) are not cycles the loop skipped:
with the daemon's summary record the counts are the daemon's own."""

from __future__ import annotations

import json
from pathlib import Path

from tests.helpers.analyze_cli import analyze
from tests.helpers.synthetic_logs import done_summary, write_log

# Cycles 100 to 119 never reached the file; the loop ran every one of them, and two of them
# missed an ENCODER frame.
DAEMON_TIMING = {
    "rate_hz": 200.0,
    "cycles": 200,
    "overruns": 0,
    "encoder_misses": 2,
    "crc_errors": 0,
    "log_drops": 20,
}
LOGGED = [k for k in range(200) if not 100 <= k < 120]


def _timing(path: Path, tmp_path: Path) -> dict[str, float]:
    code, out, err = analyze("report", str(path), "--out", str(tmp_path / "report"), "--json")
    assert code == 0, err
    timing: dict[str, float] = json.loads(out)["timing"]
    return timing


def test_cycles_the_log_dropped_are_not_counted_as_overruns(tmp_path: Path) -> None:
    path = write_log(tmp_path / "run.mcap", LOGGED, done_summary(DAEMON_TIMING))
    timing = _timing(path, tmp_path)
    assert timing["overruns"] == 0 and timing["log_drops"] == 20
    assert timing["encoder_misses"] == 2 and timing["cycles"] == len(LOGGED)
    code, out, _ = analyze("check", str(path), "--max-overruns", "0")
    assert code == 0, out


def test_without_a_summary_record_a_gap_in_the_cycles_counts_as_skipped(tmp_path: Path) -> None:
    path = write_log(tmp_path / "run.mcap", LOGGED, None)
    assert _timing(path, tmp_path)["overruns"] == 20

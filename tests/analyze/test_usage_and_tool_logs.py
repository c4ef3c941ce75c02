"""Usage errors exit 2, `check` bounds every figure, and `info` knows a bring-up log."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from firmware_protocol import Frame
from tests.helpers.analyze_cli import analyze
from tests.helpers.closed_pipe import run_into_a_closed_pipe
from tools.analyze.check import BOUNDS
from tools.bringup.recording import FrameRecorder


def test_export_without_an_output_is_a_usage_error(short_afsmc: dict[str, Any]) -> None:
    code, _, err = analyze("export", short_afsmc["log"])
    assert code == 2 and "--csv" in err and "--candump" in err and err.count("\n") == 1


def test_compare_with_one_log_is_a_usage_error(short_afsmc: dict[str, Any], tmp_path: Path) -> None:
    code, _, err = analyze("compare", short_afsmc["log"], "--out", str(tmp_path / "c"))
    assert code == 2 and "two run logs" in err and err.count("\n") == 1
    assert not (tmp_path / "c").exists()


def test_compare_with_a_log_it_refuses_writes_no_directory(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    missing = tmp_path / "typo.mcap"
    out = tmp_path / "c"
    code, _, err = analyze("compare", short_afsmc["log"], str(missing), "--out", str(out))
    assert code == 2 and str(missing) in err and err.count("\n") == 1
    assert not out.exists()


def test_compare_into_a_file_says_it_cannot_create_the_directory(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    taken = tmp_path / "cmp"
    taken.write_text("")
    code, _, err = analyze("compare", short_afsmc["log"], short_afsmc["log"], "--out", str(taken))
    assert code == 1 and err.count("\n") == 1
    assert err.startswith(f"afsmc-analyze: {taken}: cannot create the comparison directory")


def test_check_has_a_bound_for_every_metric_and_timing_figure(
    short_afsmc: dict[str, Any],
) -> None:
    bounded = {(b.section, b.key) for b in BOUNDS}
    figures = {("metrics", key) for key in short_afsmc["metrics"]}
    figures |= {("timing", key) for key in short_afsmc["timing"]} - {
        ("timing", "rate_hz"),
        ("timing", "cycles"),
    }
    assert figures == bounded


def test_check_bounds_effort_median_timing_and_log_drops(short_afsmc: dict[str, Any]) -> None:
    effort = short_afsmc["metrics"]["effort_n2m2s"]
    code, out, _ = analyze(
        "check",
        short_afsmc["log"],
        "--max-effort-n2m2s",
        str(effort * 0.99),
        "--max-jitter-p50-us",
        "1",
        "--max-compute-p50-us",
        "1e9",
        "--max-log-drops",
        "0",
    )
    assert code == 1
    assert [line.split(" =")[0] for line in out.splitlines()] == [
        "FAIL effort_n2m2s",
        "ok   jitter_p50_us",
        "ok   compute_p50_us",
        "ok   log_drops",
    ]


def _bringup_log(path: Path) -> Path:
    recorder = FrameRecorder(path, ["scan", "--interface", "virtual"])
    recorder.note("scanning nodes 1 to 2")
    recorder.frame(Frame(0x701, bytes([0x01, 0x02])), tx=True)
    recorder.close()
    return path


def test_info_tells_a_bring_up_log_from_a_daemon_run(tmp_path: Path) -> None:
    path = _bringup_log(tmp_path / "bringup.mcap")
    code, out, err = analyze("info", str(path))
    assert code == 0, err
    assert "did not end in order" not in out
    assert "written by:  afsmc-bringup" in out and "scan --interface virtual" in out
    assert "scanning nodes 1 to 2" in out and "ended:       closed in order" in out


def test_check_on_a_bring_up_log_says_it_has_no_control_cycles(tmp_path: Path) -> None:
    path = _bringup_log(tmp_path / "bringup.mcap")
    code, _, err = analyze("check", str(path), "--max-log-drops", "0")
    assert code == 1 and "a log of afsmc-bringup, which has no control cycles" in err


def test_info_into_a_pipe_whose_reader_has_gone_ends_quietly(short_afsmc: dict[str, Any]) -> None:
    """`afsmc-analyze info RUN.mcap | head -1`: no traceback, the shell's code for SIGPIPE."""
    script = Path(sys.executable).parent / "afsmc-analyze"
    assert run_into_a_closed_pipe([str(script), "info", short_afsmc["log"]]) == (141, "")


def test_debug_after_the_command_shows_the_traceback(tmp_path: Path) -> None:
    code, _, err = analyze("info", str(tmp_path / "missing.mcap"), "--debug")
    assert code == 2
    assert err.startswith("Traceback (most recent call last)") and "missing.mcap" in err

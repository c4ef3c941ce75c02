from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.config.emulation import Faults
from afsmc_hil.emulation.harness import EmulatorRun, run_on_emulator
from tests.helpers.analyze_cli import Report, analyze

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_report_metrics_equal_those_the_demo_printed(
    full_afsmc: dict[str, Any], full_afsmc_report: Report
) -> None:
    record = full_afsmc_report.record
    assert record["metrics"].keys() == full_afsmc["metrics"].keys()
    for key, printed in full_afsmc["metrics"].items():
        got = record["metrics"][key]
        assert (got is None) == (printed is None), key
        if printed is not None:
            assert abs(got - printed) <= 1e-12 * max(1.0, abs(printed)), key


def test_report_timing_has_the_demo_keys_and_its_percentiles(
    full_afsmc: dict[str, Any], full_afsmc_report: Report
) -> None:
    timing = full_afsmc_report.record["timing"]
    assert list(timing) == list(full_afsmc["timing"])
    for key in (
        "cycles",
        "jitter_p50_us",
        "jitter_p99_us",
        "compute_p50_us",
        "compute_p99_us",
        "send_p50_us",
        "send_p99_us",
    ):
        assert timing[key] == full_afsmc["timing"][key], key
    assert timing["crc_errors"] == full_afsmc["timing"]["crc_errors"] == 0


def test_report_plots_are_non_empty_png_images(short_afsmc_report: Report) -> None:
    plots = [Path(p) for p in short_afsmc_report.record["plots"]]
    names = {p.name for p in plots}
    assert {"trajectory.png", "tracking_x.png", "tracking_y.png", "errors.png"} <= names
    assert {"torques.png", "internals.png", "lateness.png", "frames.png"} <= names
    for p in plots:
        data = p.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 5_000, p
    page = (short_afsmc_report.out / "report.md").read_text()
    assert all(f"({p.name})" in page for p in plots)


def test_info_names_controller_scenario_and_channels(short_afsmc: dict[str, Any]) -> None:
    code, out, _ = analyze("info", short_afsmc["log"])
    assert code == 0
    assert "afsmc" in out and "paper-circle" in out and "complete:    yes" in out
    assert "/afsmc/controller" in out and "RUNNING" in out


def test_compare_writes_the_overlaid_paper_figures(
    short_afsmc: dict[str, Any], short_smc: dict[str, Any], tmp_path: Path
) -> None:
    code, out, _ = analyze("compare", short_smc["log"], short_afsmc["log"], "--out", str(tmp_path))
    assert code == 0
    assert "| `rmse_m` |" in out and "smc" in out and "afsmc" in out
    for name in ("trajectories.png", "tracking_x.png", "tracking_y.png"):
        assert (tmp_path / name).read_bytes().startswith(PNG_MAGIC)


def test_report_counts_the_crc_rejections_the_daemon_counted(tmp_path: Path) -> None:
    # One frame in fifty corrupted in flight: the E2E CRC rejects the ENCODER frames it hits.
    run = run_on_emulator(
        config_for_scenario("paper-circle", bus={"interface": "virtual"}, loop={"duration_s": 2.0}),
        faults=Faults(corrupt_probability=0.02),
        log_dir=tmp_path / "logs",
    )
    assert run.log_path is not None
    counted = run.result.timing["crc_errors"]
    assert counted > 0
    code, out, _ = analyze("report", str(run.log_path), "--out", str(tmp_path / "report"), "--json")
    assert code == 0
    record = json.loads(out)
    assert record["timing"]["crc_errors"] == counted
    assert record["frames"]["crc_rejections"] == counted


def test_compare_keeps_apart_runs_whose_files_have_the_same_name(
    short_afsmc: dict[str, Any], full_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    # Logs of two jobs, each saved as run.mcap: each keeps its own column and JSON entry.
    (tmp_path / "before").mkdir()
    (tmp_path / "after").mkdir()
    before, after = tmp_path / "before" / "run.mcap", tmp_path / "after" / "run.mcap"
    before.write_bytes(Path(short_afsmc["log"]).read_bytes())
    after.write_bytes(Path(full_afsmc["log"]).read_bytes())
    code, out, err = analyze(
        "compare", str(before), str(after), "--out", str(tmp_path / "c"), "--json"
    )
    assert code == 0, err
    record = json.loads(out)
    assert len(record) == 2
    assert sorted(r["timing"]["cycles"] for r in record.values()) == sorted(
        [short_afsmc["timing"]["cycles"], full_afsmc["timing"]["cycles"]]
    )
    assert all(str(before) in label or str(after) in label for label in record)


def test_report_and_compare_say_a_run_ended_in_fault(
    short_afsmc: dict[str, Any], short_afsmc_report: Report, heartbeat_fault: Path, tmp_path: Path
) -> None:
    # Heartbeats of the right driver stop mid-run: the daemon ends in FAULT after 1.5 s of
    # tracking. Its figures cover only that part, and the report must not pass them off as a
    # whole run's.
    log = str(heartbeat_fault)
    code, out, _ = analyze("report", log, "--out", str(tmp_path / "report"))
    assert code == 0
    assert "ended: FAULT (fault cause: heartbeat stale)" in out
    page = (tmp_path / "report" / "report.md").read_text()
    assert "**Ended: FAULT (fault cause: heartbeat stale).**" in page
    _, out, _ = analyze("report", log, "--out", str(tmp_path / "report"), "--json")
    assert json.loads(out)["ended"] == "FAULT"
    assert short_afsmc_report.record["ended"] == "DONE"
    code, out, _ = analyze("compare", short_afsmc["log"], log, "--out", str(tmp_path / "cmp"))
    assert code == 0
    assert "| ended | DONE | FAULT |" in out.splitlines()


def test_compare_of_runs_at_different_rates_says_their_chattering_does_not_compare(
    short_afsmc: dict[str, Any], run_1khz: EmulatorRun, tmp_path: Path
) -> None:
    assert run_1khz.log_path is not None
    out_dir = tmp_path / "cmp"
    code, _, err = analyze(
        "compare", short_afsmc["log"], str(run_1khz.log_path), "--out", str(out_dir)
    )
    assert code == 0
    note = (
        "the runs are at different control rates (200, 1000 Hz): their chattering "
        "(torque_tv_per_s) compares only at equal rates"
    )
    assert err == f"afsmc-analyze compare: warning: {note}\n"
    assert f"Note: {note}." in (out_dir / "compare.md").read_text()


def test_compare_of_runs_at_one_rate_gives_no_rate_note(
    short_afsmc: dict[str, Any], short_smc: dict[str, Any], tmp_path: Path
) -> None:
    code, _, err = analyze("compare", short_smc["log"], short_afsmc["log"], "--out", str(tmp_path))
    assert code == 0 and err == ""
    assert "Note:" not in (tmp_path / "compare.md").read_text()

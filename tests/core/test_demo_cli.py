"""`afsmc-hil demo` prints the metrics of a lockstep run, as a table or as JSON."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path
from typing import Any

import pytest

from afsmc_hil.cli import demo as demo_cli
from afsmc_hil.cli import main
from afsmc_hil.emulation.harness import run_on_emulator

METRIC_KEYS = {
    "settle_time_s",
    "iae_m_s",
    "rmse_m",
    "steady_rmse_m",
    "steady_max_error_m",
    "steady_max_heading_error_rad",
    "torque_tv_per_s",
    "run_torque_tv_per_s",
    "effort_n2m2s",
    "peak_torque_nm",
    "saturation_fraction",
}
SHORT = "duration_s = 2.0\n[metrics]\nsteady_start_s = 1.0\n"
TIMING_KEYS = {
    "rate_hz",
    "cycles",
    "overruns",
    "jitter_p50_us",
    "jitter_p99_us",
    "jitter_max_us",
    "compute_p50_us",
    "compute_p99_us",
    "send_p50_us",
    "send_p99_us",
    "encoder_misses",
    "crc_errors",
    "counter_errors",
    "log_drops",
}


@pytest.fixture(autouse=True)
def _logs_in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the demo's default log folder is ./runs: keep the tests' logs out of the work tree
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def short_scenario(tmp_path: Path) -> Path:
    path = tmp_path / "short-circle.toml"
    path.write_text(SHORT, encoding="utf-8")
    return path


def test_json_has_exactly_the_documented_keys(
    short_scenario: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["demo", "--scenario", str(short_scenario), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert set(record) == {"scenario", "controller", "metrics", "timing", "log"}
    assert (record["scenario"], record["controller"]) == ("short-circle", "afsmc")
    assert set(record["metrics"]) == METRIC_KEYS
    assert set(record["timing"]) == TIMING_KEYS
    assert record["timing"]["cycles"] == 401 and record["timing"]["encoder_misses"] == 0
    assert Path(record["log"]).stat().st_size > 0


def test_defaults_are_the_paper_circle_and_the_afsmc(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert (record["scenario"], record["controller"]) == ("paper-circle", "afsmc")
    assert record["metrics"]["settle_time_s"] <= 1.5


def test_never_settling_is_null_in_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "too-short.toml"
    path.write_text("duration_s = 0.5\n", encoding="utf-8")
    assert main(["demo", "--scenario", str(path), "--json", "--controller", "smc"]) == 0
    metrics = json.loads(capsys.readouterr().out)["metrics"]
    assert metrics["settle_time_s"] is None
    assert metrics["steady_max_error_m"] is None


def test_compare_prints_every_controller_side_by_side(
    short_scenario: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["demo", "--scenario", str(short_scenario), "--compare"]) == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if "afsmc" in line and "kanayama" in line)
    assert header.split() == ["afsmc", "smc", "kanayama", "afsmc2"]
    assert "settling time [s]" in out
    assert "torque variation (chattering) [N m/s]" in out


def test_compare_as_json_prints_one_object_per_controller(
    short_scenario: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["demo", "--scenario", str(short_scenario), "--compare", "--json"]) == 0
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["controller"] for r in records] == ["afsmc", "smc", "kanayama", "afsmc2"]


def test_a_bad_scenario_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[reference]\nradius_m = -1.0\n", encoding="utf-8")
    assert main(["demo", "--scenario", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("afsmc-hil: error: ") and "reference.radius_m" in err


def test_debug_shows_the_exception(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown scenario"):
        main(["demo", "--scenario", "no-such-scenario", "--debug"])


def test_the_demo_writes_one_mcap_log_per_run_where_asked(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    assert main(["demo", "--duration", "0.5", "--compare", "--log-dir", str(logs)]) == 0
    assert sorted(p.name.split("-", 1)[1] for p in logs.iterdir()) == [
        "paper-circle-afsmc.mcap",
        "paper-circle-afsmc2.mcap",
        "paper-circle-kanayama.mcap",
        "paper-circle-smc.mcap",
    ]


def test_no_command_prints_usage_and_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "demo" in capsys.readouterr().err


def test_the_table_says_the_duration_the_runs_had(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--duration", "0.5", "--no-log"]) == 0
    assert "0.5 s at 200 Hz with encoder odometry" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--scenario", "no-such-scenario"], "--scenario: unknown scenario 'no-such-scenario'"),
        (
            ["--duration", "inf"],
            "--duration: expected a positive number of seconds, at most 1e+09, got inf",
        ),
        (
            ["--duration", "1e308"],
            "--duration: expected a positive number of seconds, at most 1e+09, got 1e+308",
        ),
        (
            ["--duration", "0.001"],
            "--duration: 0.001 s is shorter than one control period (5 ms at 200 Hz)",
        ),
    ],
)
def test_a_bad_option_is_an_error_naming_the_option(
    argv: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["demo", "--no-log", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"afsmc-hil: error: {says}") and err.count("\n") == 1


def test_a_run_that_ends_in_fault_exits_1_saying_where_its_log_is(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "mute.toml"
    path.write_text("duration_s = 1.0\n[faults]\nmute_node_id = 1\n", encoding="utf-8")
    logs = tmp_path / "logs"
    assert main(["demo", "--scenario", str(path), "--log-dir", str(logs)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "afsmc run ended in FAULT" in err
    (log,) = logs.iterdir()
    assert f"(log {log})" in err


def test_a_run_that_ends_in_fault_is_a_json_record_saying_how_it_ended(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "mute.toml"
    path.write_text("duration_s = 1.0\n[faults]\nmute_node_id = 1\n", encoding="utf-8")
    logs = tmp_path / "logs"
    assert main(["demo", "--scenario", str(path), "--log-dir", str(logs), "--json"]) == 1
    out, err = capsys.readouterr()
    record = json.loads(out)
    assert set(record) == {
        "scenario",
        "controller",
        "state",
        "cause",
        "message",
        "metrics",
        "timing",
        "log",
    }
    assert (record["controller"], record["state"], record["metrics"]) == ("afsmc", "FAULT", None)
    assert record["cause"] == "parameter not accepted" and record["message"] in err
    assert set(record["timing"]) == TIMING_KEYS
    (log,) = logs.iterdir()
    assert record["log"] == str(log)


class _SignalAfterSends:
    """A transport that sends this process `signum` after `sends` frames, as Ctrl-C would."""

    def __init__(self, inner: Any, signum: int, sends: int) -> None:
        self.inner = inner
        self.signum = signum
        self.left = sends

    def send(self, frame: Any) -> None:
        self.inner.send(frame)
        self.left -= 1
        if self.left == 0:
            os.kill(os.getpid(), self.signum)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_the_compare_in_the_run_it_cuts_short(
    signum: int, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    started: list[str] = []

    def run_cut_in_the_second(config: Any, **options: Any) -> Any:
        started.append(config.scenario.controller.type)
        if len(started) == 2:
            options["wrap_transport"] = lambda inner: _SignalAfterSends(inner, signum, sends=300)
        return run_on_emulator(config, **options)

    monkeypatch.setattr(demo_cli, "run_on_emulator", run_cut_in_the_second)
    logs = tmp_path / "logs"
    argv = ["demo", "--compare", "--json", "--duration", "2", "--log-dir", str(logs)]
    assert main(argv) == 128 + signum
    out, err = capsys.readouterr()
    assert started == ["afsmc", "smc"]  # kanayama did not start
    assert [json.loads(line)["controller"] for line in out.splitlines()] == ["afsmc"]
    (smc_log,) = (p for p in logs.iterdir() if p.name.endswith("-smc.mcap"))
    assert err.count("\n") == 1
    assert err.startswith(f"afsmc-hil demo: stopped by {signal.Signals(signum).name}: the smc run")
    assert f"(log {smc_log})" in err


def test_duration_runs_that_long_even_past_the_scenarios_own(
    short_scenario: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert "instead of the scenario's duration_s" in " ".join(capsys.readouterr().out.split())
    assert main(["demo", "--scenario", str(short_scenario), "--duration", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["timing"]["cycles"] == 601  # 2 s in the file


def test_a_fault_record_has_the_figures_of_the_part_that_ran(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shipped = Path(__file__).resolve().parents[2] / "scenarios" / "paper-circle.toml"
    weak = shipped.read_text(encoding="utf-8").replace(
        "torque_limit_nm = 0.5", "torque_limit_nm = 0.01"
    )
    path = tmp_path / "weak.toml"
    path.write_text(weak.replace("duration_s = 20.0", "duration_s = 12.0"), encoding="utf-8")
    assert main(["demo", "--scenario", str(path), "--no-log", "--json"]) == 1
    record = json.loads(capsys.readouterr().out)
    assert (record["state"], record["cause"]) == ("FAULT", "tracking error beyond the safety limit")
    assert set(record["metrics"]) == METRIC_KEYS
    assert record["metrics"]["settle_time_s"] is None and record["metrics"]["rmse_m"] > 0.1
    assert record["timing"]["cycles"] < 12 * 200

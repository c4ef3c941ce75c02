"""Combinations of daemon keys that cannot work are errors when the config is read."""

from __future__ import annotations

from pathlib import Path

import pytest

from afsmc_hil.config.daemon import load_config
from afsmc_hil.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]


def write(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def error_of(path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_a_watchdog_shorter_than_three_control_periods_is_an_error(tmp_path: Path) -> None:
    # 100 Hz: a period of 10 ms; one lost TORQUE frame leaves 20 ms and more between two.
    path = write(tmp_path, "[loop]\nrate_hz = 100\n[safety]\ndriver_watchdog_ms = 25\n")
    message = error_of(path)
    assert message.startswith(f"{path}: key 'safety.driver_watchdog_ms': ")
    assert "at least 3 control periods (30 ms at 100 Hz, loop.rate_hz)" in message
    assert message.endswith("got 25 ms")


def test_a_watchdog_of_exactly_three_control_periods_is_accepted(tmp_path: Path) -> None:
    path = write(tmp_path, "[loop]\nrate_hz = 300\n[safety]\ndriver_watchdog_ms = 10\n")
    assert load_config(path).settings.safety.driver_watchdog_ms == 10


def test_the_watchdog_is_checked_against_the_scenario_rate_too(tmp_path: Path) -> None:
    path = write(tmp_path, "control_rate_hz = 50.0\n[safety]\ndriver_watchdog_ms = 40\n")
    assert "(60 ms at 50 Hz, control_rate_hz)" in error_of(path)


def test_a_heartbeat_timeout_not_above_the_drivers_heartbeat_period_is_an_error(
    tmp_path: Path,
) -> None:
    path = write(tmp_path, "[safety]\nheartbeat_timeout_s = 0.1\n")
    message = error_of(path)
    assert message.startswith(f"{path}: key 'safety.heartbeat_timeout_s': ")
    assert "HEARTBEAT period of 100 ms" in message
    assert message.endswith("got 0.1 s")


def test_a_heartbeat_timeout_just_above_the_heartbeat_period_is_accepted(tmp_path: Path) -> None:
    path = write(tmp_path, "[safety]\nheartbeat_timeout_s = 0.12\n")
    assert load_config(path).settings.safety.heartbeat_timeout_s == 0.12


def test_a_control_rate_above_the_loops_limit_is_an_error_naming_control_rate_hz(
    tmp_path: Path,
) -> None:
    path = write(tmp_path, "control_rate_hz = 5000.0\n[safety]\ndriver_watchdog_ms = 25\n")
    message = error_of(path)
    assert message.startswith(f"{path}: key 'control_rate_hz': the control rate 5000 Hz is ")
    assert "limit of 2000 Hz" in message


def test_a_base_scenarios_rate_above_the_limit_names_the_scenario_it_came_from(
    tmp_path: Path,
) -> None:
    base = write(tmp_path, "control_rate_hz = 4000.0\n", name="fast.toml")
    path = write(tmp_path, f'scenario = "{base}"\n')
    message = error_of(path)
    assert message.startswith(f"{path}: key 'control_rate_hz': ")
    assert f"4000 Hz (from the scenario {base})" in message


def test_loop_rate_hz_overrides_a_scenario_rate_above_the_limit(tmp_path: Path) -> None:
    path = write(tmp_path, "control_rate_hz = 5000.0\n[loop]\nrate_hz = 1000.0\n")
    assert load_config(path).rate_hz == 1000.0


@pytest.mark.parametrize("name", ["example.toml"])
def test_the_shipped_configs_pass_the_cross_checks(name: str) -> None:
    load_config(REPO / "config" / name)

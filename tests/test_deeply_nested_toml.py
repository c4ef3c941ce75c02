"""A TOML file nested deeper than the reader can go is one line naming it and exit 2, in every
program that reads a config or scenario file, not a RecursionError traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
DEEP = "a = " + "[" * 100_000 + "\n"


def run(argv: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(BIN / argv[0]), *argv[1:]], capture_output=True, text=True, timeout=60, check=False
    )


def deep_file(tmp_path: Path) -> Path:
    path = tmp_path / "deep.toml"
    path.write_text(DEEP, encoding="utf-8")
    return path


def assert_one_line_naming(done: subprocess.CompletedProcess[str], path: Path) -> None:
    assert done.returncode == 2, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    assert done.stderr.count("\n") == 1, done.stderr[-2000:]
    assert f"{path}: nested too deeply to read" in done.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["afsmc-hil", "run", "--config"],
        ["afsmc-hil", "demo", "--no-log", "--scenario"],
        ["afsmc-sim", "--scenario"],
        ["afsmc-hil", "sweep", "--out", "unused"],
    ],
    ids=["run", "demo", "sim", "sweep"],
)
def test_a_deeply_nested_file_is_one_line_and_exit_2(tmp_path: Path, argv: list[str]) -> None:
    path = deep_file(tmp_path)
    assert_one_line_naming(run([*argv, str(path)]), path)


def test_a_deeply_nested_scenario_a_config_builds_on_is_named_with_the_config_key(
    tmp_path: Path,
) -> None:
    path = deep_file(tmp_path)
    config = tmp_path / "robot.toml"
    config.write_text('scenario = "deep.toml"\n', encoding="utf-8")
    done = run(["afsmc-hil", "run", "--config", str(config)])
    assert_one_line_naming(done, path)
    assert f"{config}: key 'scenario': " in done.stderr


def test_debug_shows_the_traceback_of_the_error(tmp_path: Path) -> None:
    path = deep_file(tmp_path)
    done = run(["afsmc-hil", "--debug", "run", "--config", str(path)])
    assert done.returncode == 1
    assert "ConfigError" in done.stderr
    assert "RecursionError" not in done.stderr

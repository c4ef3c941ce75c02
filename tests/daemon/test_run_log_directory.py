"""`afsmc-hil run` and `demo` with a log directory they cannot use: one line, exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest

from afsmc_hil.cli import main

# A bus that does not exist: were it opened, the run would end with exit 1 and its own message.
NO_BUS = 'scenario = "paper-circle"\n[bus]\ninterface = "socketcan"\nchannel = "can9"\n'


def write(tmp_path: Path, text: str = "") -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(NO_BUS + text, encoding="utf-8")
    return path


def a_file(tmp_path: Path) -> Path:
    path = tmp_path / "a-file"
    path.write_text("not a folder\n", encoding="utf-8")
    return path


def test_a_log_dir_under_a_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log_dir = a_file(tmp_path) / "sub"
    assert main(["run", "--config", str(write(tmp_path)), "--log-dir", str(log_dir)]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"afsmc-hil: error: --log-dir: cannot use the log directory {log_dir}: Not a directory\n"
    )


def test_a_log_dir_that_is_a_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log_dir = a_file(tmp_path)
    assert main(["run", "--config", str(write(tmp_path)), "--log-dir", str(log_dir)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"cannot use the log directory {log_dir}: it exists and is not a directory" in err


def test_an_unusable_log_directory_key_names_the_config_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("AFSMC_LOG_DIR", raising=False)
    log_dir = a_file(tmp_path) / "runs"
    config = write(tmp_path, f'[log]\ndirectory = "{log_dir}"\n')
    assert main(["run", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"afsmc-hil: error: {config}: key 'log.directory': cannot use the log directory "
        f"{log_dir}: Not a directory\n"
    )


def test_an_unusable_afsmc_log_dir_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    log_dir = a_file(tmp_path) / "runs"
    monkeypatch.setenv("AFSMC_LOG_DIR", str(log_dir))
    assert main(["run", "--config", str(write(tmp_path))]) == 2
    assert "AFSMC_LOG_DIR: cannot use the log directory" in capsys.readouterr().err


def test_a_missing_log_directory_is_created_before_the_bus_is_opened(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log_dir = tmp_path / "logs" / "robot"
    assert main(["run", "--config", str(write(tmp_path)), "--log-dir", str(log_dir)]) == 1
    assert log_dir.is_dir()
    assert "can9" in capsys.readouterr().err  # the bus error, not a log directory one


def test_no_log_directory_is_needed_when_the_log_is_off(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log_dir = a_file(tmp_path) / "sub"
    config = write(tmp_path, "[log]\nenabled = false\n")
    assert main(["run", "--config", str(config), "--log-dir", str(log_dir)]) == 1
    assert "log directory" not in capsys.readouterr().err


def test_the_demo_with_a_log_dir_it_cannot_use_is_one_line_and_exit_2_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log_dir = a_file(tmp_path) / "sub"
    assert main(["demo", "--duration", "0.1", "--log-dir", str(log_dir)]) == 2
    captured = capsys.readouterr()
    assert captured.err == (
        f"afsmc-hil: error: --log-dir: cannot use the log directory {log_dir}: Not a directory\n"
    )
    assert captured.out == ""  # no run, no metrics

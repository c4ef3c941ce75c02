"""Ctrl-C while `afsmc-hil run` starts up, before its safe-stop handlers are in place (the log
writer starting, the bus opening): one line and exit 130, as a shell expects, not a traceback;
the bus is closed on the way out."""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import pytest

from afsmc_hil import transport
from afsmc_hil.cli import main
from afsmc_hil.cli import run as run_cli


def test_ctrl_c_during_start_up_is_one_line_and_exit_130(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "robot.toml"
    config.write_text(
        'scenario = "paper-circle"\n'
        f'[bus]\ninterface = "virtual"\nchannel = "interrupted-{uuid.uuid4()}"\n',
        encoding="utf-8",
    )
    closed: list[bool] = []
    open_transport = transport.open_transport

    def opened(*args: Any, **kwargs: Any) -> Any:
        bus = open_transport(*args, **kwargs)
        close = bus.close

        def close_and_note() -> None:
            closed.append(True)
            close()

        bus.close = close_and_note  # type: ignore[method-assign]
        return bus

    def interrupted(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(run_cli, "open_transport", opened)
    monkeypatch.setattr(run_cli, "open_run_log", interrupted)
    code = main(["run", "--config", str(config), "--log-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 130
    assert err.strip() == "afsmc-hil: interrupted"
    assert closed == [True]

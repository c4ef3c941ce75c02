"""One error hierarchy: every error class of afsmc_hil and sim_device is an AfsmcHilError, keeps
the built-in base its callers catch, and each command line reports it as before."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

import pytest

import afsmc_hil
import sim_device
from afsmc_hil.cli import main as afsmc_hil_main
from afsmc_hil.cli import run as run_cli
from afsmc_hil.errors import AfsmcHilError
from afsmc_hil.runlog.cdr import MessageDefinitionError
from afsmc_hil.runlog.sink import LogSinkError
from afsmc_hil.transport import TransportError
from sim_device.flash import FlashError
from tools.bringup_cli import main as bringup_main


def _error_classes() -> dict[str, type[BaseException]]:
    """Every exception class defined in a module of afsmc_hil or sim_device, by its name;
    interrupts (KeyboardInterrupt's subclasses) are not errors."""
    found: dict[str, type[BaseException]] = {}
    for package in (afsmc_hil, sim_device):
        for module_info in pkgutil.walk_packages(package.__path__, f"{package.__name__}."):
            module = importlib.import_module(module_info.name)
            for name, value in vars(module).items():
                if (
                    inspect.isclass(value)
                    and issubclass(value, BaseException)
                    and not issubclass(value, KeyboardInterrupt)
                    and value.__module__ == module.__name__
                ):
                    found[f"{module.__name__}.{name}"] = value
    return found


def test_every_error_class_of_afsmc_hil_and_sim_device_is_an_afsmc_hil_error() -> None:
    classes = _error_classes()
    assert "afsmc_hil.transport.TransportError" in classes
    outside = [name for name, cls in classes.items() if not issubclass(cls, AfsmcHilError)]
    assert outside == []


@pytest.mark.parametrize(
    ("error", "builtin"),
    [
        (TransportError, OSError),
        (LogSinkError, RuntimeError),
        (MessageDefinitionError, ValueError),
        (FlashError, ValueError),
    ],
)
def test_an_error_keeps_the_builtin_base_its_callers_catch(
    error: type[AfsmcHilError], builtin: type[Exception]
) -> None:
    assert issubclass(error, builtin)
    assert str(error("it names the thing")) == "it names the thing"


def _robot_config(tmp_path: Path, bus: str, log: str) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(f'scenario = "paper-circle"\n[bus]\n{bus}\n[log]\n{log}\n', encoding="utf-8")
    return path


def test_afsmc_hil_run_reports_a_bus_it_cannot_open_in_one_line_and_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # No CAN on this kernel, or no can9 on one with CAN: the bus cannot be opened either way.
    config = _robot_config(tmp_path, 'interface = "socketcan"\nchannel = "can9"', "enabled = false")
    assert afsmc_hil_main(["run", "--config", str(config)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("afsmc-hil: error: cannot open CAN interface socketcan channel can9: ")
    assert err.count("\n") == 1


def test_afsmc_hil_run_reports_a_log_it_cannot_start_in_one_line_and_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_writer(*args: object, **kwargs: object) -> None:
        raise LogSinkError("cannot start the log writer for run.mcap: it exited with code 1")

    monkeypatch.setattr(run_cli, "open_run_log", no_writer)
    config = _robot_config(
        tmp_path, 'interface = "virtual"\nchannel = "nobody"', f'directory = "{tmp_path}"'
    )
    assert afsmc_hil_main(["run", "--config", str(config)]) == 1
    assert capsys.readouterr().err == (
        "afsmc-hil: error: cannot start the log writer for run.mcap: it exited with code 1\n"
    )


def test_afsmc_bringup_reports_a_bus_it_cannot_open_in_one_line_and_exits_1(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert bringup_main(["scan", "--interface", "no-such-interface", "--channel", "x"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("afsmc-bringup: error: cannot open CAN interface no-such-interface")
    assert err.count("\n") == 1

"""The systemd unit agrees with the daemon: how it is told to be ready, how it exits, what it may
touch."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
import sysconfig
import tomllib
from pathlib import Path

import pytest

from afsmc_hil.config.daemon import DaemonSettings
from afsmc_hil.config.schema import schema_rows
from afsmc_hil.daemon.loop import EXIT_CONFIG, EXIT_FAULT

UNIT = Path(__file__).resolve().parents[2] / "systemd" / "afsmc-hil.service"


def _unit(text: str | None = None) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]  # keys are case-sensitive
    parser.read_string(UNIT.read_text(encoding="utf-8") if text is None else text)
    return parser


def test_the_service_is_notify_with_a_watchdog_and_restarts_only_what_a_restart_can_fix() -> None:
    service = _unit()["Service"]
    assert service["Type"] == "notify"
    assert service["WatchdogSec"]
    assert service["Restart"] == "on-failure"  # a FAULT (exit 1) is restarted ...
    assert EXIT_FAULT == 1
    # ... a configuration the daemon refused (exit 2) is not, and a fault that comes back
    # ends the restarts.
    assert service["RestartPreventExitStatus"].split() == [str(EXIT_CONFIG)]
    unit = _unit()["Unit"]
    assert int(unit["StartLimitBurst"]) <= 5
    assert int(unit["StartLimitIntervalSec"]) >= 60


def test_the_service_starts_the_program_where_the_documented_install_puts_it() -> None:
    program = Path(_unit()["Service"]["ExecStart"].split()[0])
    pyproject = tomllib.loads((UNIT.parents[1] / "pyproject.toml").read_text(encoding="utf-8"))
    assert program.name in pyproject["project"]["scripts"]
    # A venv of its own (a distribution's Python refuses a system-wide pip install, PEP 668):
    # the unit's header and the manual (docs/daemon.md) give the commands that put it there.
    venv = program.parents[1]
    scripts = sysconfig.get_path("scripts", "venv", vars={"base": str(venv)})
    assert program.parent == Path(scripts)
    install = f"python3 -m venv {venv} && {venv}/bin/pip install ."
    readme = (UNIT.parents[1] / "docs" / "daemon.md").read_text(encoding="utf-8")
    assert install in " ".join(readme.split())
    assert install in " ".join(UNIT.read_text(encoding="utf-8").replace("#", " ").split())


def test_the_service_runs_unprivileged_with_only_can_and_unix_sockets() -> None:
    service = _unit()["Service"]
    assert service["DynamicUser"] == "yes"
    assert service["NoNewPrivileges"] == "yes"
    assert service["ProtectSystem"] == "strict"
    assert service["RestrictAddressFamilies"].split() == ["AF_CAN", "AF_UNIX"]
    assert set(service["CapabilityBoundingSet"].split()) == {"CAP_SYS_NICE", "CAP_IPC_LOCK"}
    # The log directory is the one systemd makes writable, and the daemon is told so.
    assert f"AFSMC_LOG_DIR=/var/log/{service['LogsDirectory']}" in service["Environment"]
    # Serial ports stay reachable: visible devices, and the group that owns them.
    assert service["PrivateDevices"] == "no"
    assert "dialout" in service["SupplementaryGroups"].split()


def test_the_config_keys_the_unit_names_are_the_daemons() -> None:
    keys = {row.key for row in schema_rows(DaemonSettings)}
    named = re.findall(r"\[([a-z_.]+)\] ([a-z_]+)", UNIT.read_text(encoding="utf-8"))
    assert named  # the comments say which keys the settings are for
    assert [f"{table}.{key}" for table, key in named if f"{table}.{key}" not in keys] == []


def test_the_unit_points_at_no_documentation_the_install_does_not_create() -> None:
    # The documented install (a venv under /opt, the unit and the config copied) puts no
    # README or manual page on the robot; `systemctl help` would open nothing.
    documentation = _unit()["Unit"].get("Documentation", "").split()
    assert [uri for uri in documentation if uri.startswith(("file:", "man:", "info:"))] == []


def _serial_link_unit() -> str:
    """The unit as its header tells a robot with drivers on a serial link to change it."""
    header = UNIT.read_text(encoding="utf-8").split("[Unit]")[0]
    replacements = dict(re.findall(r"^#\s+(After|Wants)=(.+)$", header, flags=re.MULTILINE))
    lines = []
    for line in UNIT.read_text(encoding="utf-8").splitlines():
        key = line.split("=")[0]
        lines.append(f"{key}={replacements[key]}" if key in replacements else line)
    return "\n".join(lines) + "\n"


def test_the_header_says_how_a_serial_link_robot_waits_for_its_port_instead_of_can0() -> None:
    unit = _unit(_serial_link_unit())["Unit"]
    assert "can0" not in unit["After"] + unit["Wants"]  # no 90 s wait for a device never made
    assert unit["Wants"].split() == ["dev-ttyACM0.device"]
    assert "dev-ttyACM0.device" in unit["After"].split()


def _systemd_complaints(unit_text: str, tmp_path: Path) -> list[str]:
    unit = tmp_path / UNIT.name
    unit.write_text(unit_text, encoding="utf-8")
    result = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    program = _unit()["Service"]["ExecStart"].split()[0]
    return [
        line
        for line in (result.stdout + result.stderr).splitlines()
        if line.strip() and program not in line  # not installed here
    ]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
def test_systemd_finds_nothing_wrong_with_the_unit_but_the_missing_program(tmp_path: Path) -> None:
    assert _systemd_complaints(UNIT.read_text(encoding="utf-8"), tmp_path) == []


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
def test_systemd_finds_nothing_wrong_with_the_serial_link_unit_either(tmp_path: Path) -> None:
    assert _systemd_complaints(_serial_link_unit(), tmp_path) == []

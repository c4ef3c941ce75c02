"""Run logs made in lockstep once per test session, with the JSON the demo printed and the
reports drawn from them. Each worker of a parallel run makes its own. The logs are shared: a test
that changes one works on a copy of it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.config.emulation import Faults
from afsmc_hil.emulation.harness import EmulatorRun, run_on_emulator
from tests.helpers.analyze_cli import Report, report
from tests.helpers.demo_cli import demo


@pytest.fixture(scope="session")
def full_afsmc(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The full 20 s AFSMC demo run."""
    return demo(tmp_path_factory.mktemp("full"), "afsmc", None)


@pytest.fixture(scope="session")
def short_afsmc(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 3 s AFSMC demo run."""
    return demo(tmp_path_factory.mktemp("short-afsmc"), "afsmc", 3.0)


@pytest.fixture(scope="session")
def short_smc(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 3 s SMC demo run."""
    return demo(tmp_path_factory.mktemp("short-smc"), "smc", 3.0)


@pytest.fixture(scope="session")
def full_afsmc_report(
    full_afsmc: dict[str, Any], tmp_path_factory: pytest.TempPathFactory
) -> Report:
    """The report of the full AFSMC demo run."""
    return report(full_afsmc["log"], tmp_path_factory.mktemp("full-afsmc-report"))


@pytest.fixture(scope="session")
def short_afsmc_report(
    short_afsmc: dict[str, Any], tmp_path_factory: pytest.TempPathFactory
) -> Report:
    """The report of the 3 s AFSMC demo run."""
    return report(short_afsmc["log"], tmp_path_factory.mktemp("short-afsmc-report"))


@pytest.fixture(scope="session")
def heartbeat_fault(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The log of a 3 s AFSMC run whose right driver's heartbeats stop at 1.5 s: the daemon
    ends it in FAULT (heartbeat stale)."""
    run = run_on_emulator(
        config_for_scenario("paper-circle", bus={"interface": "virtual"}, loop={"duration_s": 3.0}),
        faults=Faults(heartbeat_stop_node_id=2, heartbeat_stop_at_s=1.5),
        log_dir=tmp_path_factory.mktemp("heartbeat-fault"),
    )
    assert run.log_path is not None and run.result.state.value == "FAULT", run.result.message
    return run.log_path


@pytest.fixture(scope="session")
def run_1khz(tmp_path_factory: pytest.TempPathFactory) -> EmulatorRun:
    """A 2 s AFSMC run on the paper circle at 1 kHz, where only every few SYNCs bring a true
    pose."""
    config = config_for_scenario(
        "paper-circle",
        bus={"interface": "virtual"},
        loop={"rate_hz": 1000.0, "duration_s": 2.0},
    )
    return run_on_emulator(config, log_dir=tmp_path_factory.mktemp("1khz"))


@pytest.fixture(scope="session")
def report_1khz(run_1khz: EmulatorRun, tmp_path_factory: pytest.TempPathFactory) -> Report:
    """The report of the 1 kHz run."""
    assert run_1khz.log_path is not None
    return report(run_1khz.log_path, tmp_path_factory.mktemp("1khz-report"))

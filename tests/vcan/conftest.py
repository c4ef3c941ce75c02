"""Fixtures for the tests that need a real SocketCAN vcan0, marked `vcan`.

On a host without vcan0 they are skipped; `make test-vcan` runs them inside a VM that has one
(vcan/run_guest.py), where AFSMC_VCAN_REQUIRED makes a missing vcan0 a failure, not a skip.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest

from tests.helpers.candump import CandumpCapture, candump_capture
from tests.helpers.vcan_interface import VCAN_CHANNEL, missing_vcan_reason


@pytest.fixture(autouse=True)
def _require_vcan(request: pytest.FixtureRequest) -> None:
    if request.node.get_closest_marker("vcan") is None:
        return
    reason = missing_vcan_reason()
    if reason is None:
        return
    if os.environ.get("AFSMC_VCAN_REQUIRED"):
        pytest.fail(f"AFSMC_VCAN_REQUIRED is set but {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.fixture
def vcan_channel() -> str:
    return VCAN_CHANNEL


@pytest.fixture
def open_vcan_bus(vcan_channel: str) -> Iterator[Callable[[], can.BusABC]]:
    """Opens python-can socketcan buses on vcan0; every one is shut down after the test."""
    buses: list[can.BusABC] = []

    def open_bus() -> can.BusABC:
        bus = can.Bus(interface="socketcan", channel=vcan_channel)
        buses.append(bus)
        return bus

    yield open_bus
    for bus in buses:
        bus.shutdown()


@pytest.fixture
def artefact_dir(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    """A folder for what the test leaves behind: kept under AFSMC_VCAN_ARTEFACTS when set."""
    root = os.environ.get("AFSMC_VCAN_ARTEFACTS")
    if not root:
        return tmp_path
    folder = Path(root) / "tests" / re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.name)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@pytest.fixture
def candump(artefact_dir: Path, vcan_channel: str) -> Iterator[CandumpCapture]:
    """`candump -L vcan0` running into <artefact_dir>/candump.log for the test."""
    with candump_capture(artefact_dir / "candump.log", vcan_channel) as capture:
        yield capture

"""Host-side checks of what the guest steps of `make test-vcan` left in AFSMC_VCAN_ARTEFACTS.

vcan/run_guest.py runs this file on the host after the VM has exited; elsewhere it is skipped.
"""

from __future__ import annotations

import os
from pathlib import Path

import can
import pytest

from tests.vcan.capture import read_candump_log


@pytest.fixture
def guest_artefacts() -> Path:
    root = os.environ.get("AFSMC_VCAN_ARTEFACTS")
    if not root:
        pytest.skip("AFSMC_VCAN_ARTEFACTS is not set: vcan/run_guest.py runs this after the VM")
    return Path(root)


def test_guest_captures_parse_as_python_can_reads_them(guest_artefacts: Path) -> None:
    captures = sorted(guest_artefacts.glob("tests/*/candump.log"))
    assert captures, f"no tests/*/candump.log in {guest_artefacts}"
    for capture in captures:
        ours = read_candump_log(capture)
        assert ours, f"{capture} is empty"
        with can.CanutilsLogReader(capture) as reader:
            theirs = list(reader)
        assert [
            (f.timestamp_s, f.channel, f.can_id, f.is_extended_id, f.is_remote_frame, f.dlc, f.data)
            for f in ours
        ] == [
            (
                m.timestamp,
                m.channel,
                m.arbitration_id,
                m.is_extended_id,
                m.is_remote_frame,
                m.dlc,
                bytes(m.data),
            )
            for m in theirs
        ], capture

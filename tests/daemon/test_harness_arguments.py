"""What a caller of `run_on_emulator` gives the daemon it makes, in place of the harness's
own: the run's clock, and a log sink instead of a log folder."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from afsmc_hil.daemon.clock import LockstepClock
from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.emulation.harness import run_on_emulator
from tests.helpers.daemon_config import config
from tests.helpers.recording_sink import RecordingSink


class _RealTimeLockstepClock(LockstepClock):
    """Lockstep time that the loop and the log take for the wall clock."""

    realtime = True


def test_the_clock_given_to_a_run_is_the_clock_of_its_log_too(tmp_path: Path) -> None:
    run = run_on_emulator(
        config(loop={"duration_s": 0.2}), clock=_RealTimeLockstepClock(), log_dir=tmp_path
    )
    assert run.result.state is DaemonState.DONE, run.result.message
    assert run.log_path is not None
    with run.log_path.open("rb") as f:
        metadata = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert metadata["afsmc.run"]["clock"] == "realtime"


def test_a_log_folder_and_a_log_sink_together_are_refused_before_a_bus_is_opened(
    tmp_path: Path,
) -> None:
    with pytest.raises(ValueError, match="a log_dir or a log_sink, not both"):
        run_on_emulator(config(), log_dir=tmp_path, log_sink=RecordingSink())
    assert not list(tmp_path.iterdir())

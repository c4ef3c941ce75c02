"""A run's log file: its name, the sink that writes it, and the summary it ends with.

The same for the daemon on a robot (`afsmc-hil run`) and for runs on the emulator (the demo,
the sweeps, the tests): one MCAP file per run, written by a process of its own on the wall clock
and inline in lockstep.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from afsmc_hil.config.daemon import DaemonConfig
from afsmc_hil.core.metrics import TrackingMetrics
from afsmc_hil.daemon.clock import Clock
from afsmc_hil.daemon.loop import RunResult
from afsmc_hil.runlog import LogOptions, RunLogWriter
from afsmc_hil.runlog.sink import InlineLogSink, LogSink, ProcessLogSink


def run_log_path(directory: Path, scenario: str, controller: str) -> Path:
    """A new file name for a run log: UTC start time, scenario and controller."""
    directory.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    base = f"{stamp}-{scenario}-{controller}"
    path = directory / f"{base}.mcap"
    n = 1
    while path.exists():
        n += 1
        path = directory / f"{base}-{n}.mcap"
    return path


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def open_run_log(
    config: DaemonConfig,
    path: Path,
    *,
    clock: Clock,
    controller: str,
    internal_names: tuple[str, ...],
    on_emulator: bool,
    report: Callable[[str], None] | None = None,
) -> LogSink:
    """The log sink of a run: a writer process on the wall clock, inline in lockstep.
    `report` gets a line if the writer process is found gone during the run."""
    log = config.settings.log
    options = LogOptions(
        chunk_size_bytes=log.chunk_size_bytes, flush_interval_s=log.flush_interval_s
    )
    # Log times are epoch nanoseconds: the loop's clock plus this offset, fixed at start.
    epoch_offset_ns = time.time_ns() - clock.now_ns()
    run_info = {
        "controller": controller,
        "scenario": config.scenario.name,
        "rate_hz": repr(config.rate_hz),
        "clock": "realtime" if clock.realtime else "lockstep",
        "on_emulator": "true" if on_emulator else "false",
        "torque_limit_nm": repr(config.scenario.robot.torque_limit_nm),
        "settle_band_m": repr(config.scenario.metrics.settle_band_m),
        "steady_start_s": repr(config.scenario.metrics.steady_start_s),
        "config_source": config.source,
    }
    what = {
        "epoch_offset_ns": epoch_offset_ns,
        "run_info": run_info,
        "config": _jsonable(config.document),
        "internal_names": internal_names,
        "options": options,
    }
    if clock.realtime:
        return ProcessLogSink(path, **what, report=report)
    return InlineLogSink(RunLogWriter(path, **what))


def summary_metadata(result: RunResult, metrics: TrackingMetrics | None) -> dict[str, str]:
    """What the run log's `afsmc.summary` record says about how the run ended."""
    out = {
        "state": result.state.value,
        "cause": result.cause.value if result.cause else "",
        "message": result.message,
        "timing": json.dumps(result.timing),
    }
    if metrics is not None:
        out["metrics"] = json.dumps(metrics.as_dict())
    return out

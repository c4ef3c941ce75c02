"""Run logs written record by record with the daemon's own writer, for cases a demo run does
not produce on demand (cycles the log dropped, a writer left alone by its daemon)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from afsmc_hil.runlog import CanRecord, CycleRecord, RunLogWriter

RATE_HZ = 200.0
PERIOD_NS = 5_000_000
OFFSET_NS = 1_700_000_000_000_000_000
RUN_INFO = {
    "controller": "afsmc",
    "scenario": "paper-circle",
    "rate_hz": str(RATE_HZ),
    "clock": "realtime",
    "torque_limit_nm": "0.5",
}


def cycle(k: int) -> CycleRecord:
    """Cycle `k` of a run tracking the paper circle 1 mm off, on time."""
    t_s = k / RATE_HZ
    angle = 0.5 * t_s
    x_m, y_m = 0.15 * math.cos(angle), 0.15 * math.sin(angle)
    return CycleRecord(
        cycle=k,
        t_s=t_s,
        deadline_ns=k * PERIOD_NS,
        lateness_ns=50_000,
        compute_ns=100_000,
        send_ns=30_000,
        overrun=False,
        encoder_missed=0,
        x_m=x_m + 0.001,
        y_m=y_m,
        theta_rad=angle + math.pi / 2,
        v_m_s=0.075,
        w_rad_s=0.5,
        ref_x_m=x_m,
        ref_y_m=y_m,
        ref_theta_rad=angle + math.pi / 2,
        ref_v_m_s=0.075,
        ref_w_rad_s=0.5,
        torque_right_nm=0.01,
        torque_left_nm=-0.01,
        true_x_m=math.nan,
        true_y_m=math.nan,
        true_theta_rad=math.nan,
        internals=(),
    )


def done_summary(timing: Mapping[str, Any]) -> dict[str, str]:
    """The summary record of a run that ended DONE, with the daemon's timing figures."""
    return {"state": "DONE", "cause": "", "message": "", "timing": json.dumps(dict(timing))}


def write_log(
    path: Path,
    cycles: Iterable[int],
    summary: Mapping[str, str] | None = None,
    frames: Iterable[CanRecord] = (),
) -> Path:
    """A run log of the given cycles, then `frames`, closed with `summary` (None: no summary
    record)."""
    writer = RunLogWriter(
        path, epoch_offset_ns=OFFSET_NS, run_info=RUN_INFO, config={}, internal_names=()
    )
    for k in cycles:
        writer.write_cycle(cycle(k))
    for frame in frames:
        writer.write(frame)
    writer.close(summary)
    return path

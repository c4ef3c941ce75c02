"""The figures of a run read from its log: tracking metrics, loop timing, frame loss and CRC.

Pure computation on a `RunLog` already in memory. The tracking metrics come from
`afsmc_hil.core.metrics.run_metrics` on the same cycles the daemon's summary uses: the error figures
on the true pose where the emulator's TRUE_POSE was logged with a cycle, else on the estimate,
the torque figures on every cycle. The timing figures come from the daemon's own
`loop_time_figures`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from afsmc_hil.core.metrics import TrackingMetrics, Undefined, run_metrics, undefined_figures
from afsmc_hil.daemon.loop import loop_time_figures
from afsmc_hil.runlog import TOPIC_CAN_RX, TOPIC_CONTROLLER, TOPIC_TIMING
from firmware_protocol import e2e, encoder_id

from .errors import AnalysisError, UnreadableLog
from .run_log import Columns, RunLog


@dataclass(frozen=True)
class Samples:
    """One row per RUNNING cycle: what the metrics and the plots are drawn from."""

    t_s: np.ndarray
    estimate: np.ndarray  # (n, 3) x, y, theta
    reference: np.ndarray  # (n, 3)
    true: np.ndarray  # (n, 3), NaN where the cycle got no TRUE_POSE
    torque: np.ndarray  # (n, 2) right, left

    @property
    def has_true(self) -> bool:
        return bool(self.true.size) and not bool(np.isnan(self.true).all())


# The controller fields the figures are drawn from (the true pose is optional).
_CONTROLLER_NEEDS = (
    "t_s",
    "x_m",
    "y_m",
    "theta_rad",
    "ref_x_m",
    "ref_y_m",
    "ref_theta_rad",
    "torque_right_nm",
    "torque_left_nm",
)


def samples(run: RunLog) -> Samples:
    if run.tool is not None:
        raise AnalysisError(f"{run.path}: a log of {run.tool}, which has no control cycles")
    ctrl = run.columns(TOPIC_CONTROLLER)
    if ctrl.get("log_time_ns", np.zeros(0)).size < 2:
        raise AnalysisError(f"{run.path}: fewer than two control cycles were logged")
    missing = [name for name in _CONTROLLER_NEEDS if name not in ctrl]
    if missing:
        raise UnreadableLog(
            f"{run.path}: {TOPIC_CONTROLLER} has no field {', '.join(missing)}: not the "
            "message afsmc-hil writes"
        )

    t_s = ctrl["t_s"]
    step = np.diff(t_s)
    if not np.all(step > 0.0):  # also NaN
        k = int(np.flatnonzero(~(step > 0.0))[0])
        raise UnreadableLog(
            f"{run.path}: {TOPIC_CONTROLLER}: the cycle times do not increase "
            f"(t_s {float(t_s[k])!r} then {float(t_s[k + 1])!r}): a damaged message"
        )

    def stack(*names: str) -> np.ndarray:
        return np.column_stack([ctrl[n] for n in names])

    true = (
        stack("true_x_m", "true_y_m", "true_theta_rad")
        if all(n in ctrl for n in ("true_x_m", "true_y_m", "true_theta_rad"))
        else np.full((ctrl["t_s"].size, 3), np.nan)
    )
    return Samples(
        t_s=ctrl["t_s"],
        estimate=stack("x_m", "y_m", "theta_rad"),
        reference=stack("ref_x_m", "ref_y_m", "ref_theta_rad"),
        true=true,
        torque=stack("torque_right_nm", "torque_left_nm"),
    )


def _info_float(run: RunLog, key: str, default: float) -> float:
    value = run.run_info.get(key)
    return default if value is None else float(value)


def metrics(run: RunLog, s: Samples | None = None) -> TrackingMetrics:
    """control.md section 6, as the daemon computes it for its run summary: the error figures
    on the true pose when logged, else on the estimate; the torque figures on every cycle."""
    s = s or samples(run)
    return run_metrics(
        time_s=s.t_s,
        estimate=s.estimate,
        reference=s.reference,
        true=s.true,
        torque=s.torque,
        torque_limit_nm=_info_float(run, "torque_limit_nm", math.inf),
        settle_band_m=_info_float(run, "settle_band_m", 0.005),
        steady_start_s=_info_float(run, "steady_start_s", 10.0),
    )


def undefined(run: RunLog, m: TrackingMetrics, s: Samples | None = None) -> list[Undefined]:
    """Why the figures of merit `m` of `run` that are not defined are not, with the band and
    the steady window the metrics were computed with."""
    s = s or samples(run)
    return undefined_figures(
        m,
        duration_s=float(s.t_s[-1] - s.t_s[0]),
        settle_band_m=_info_float(run, "settle_band_m", 0.005),
        steady_start_s=_info_float(run, "steady_start_s", 10.0),
    )


def encoder_ids(run: RunLog) -> tuple[int, int]:
    bus = run.config.get("bus", {})
    return encoder_id(int(bus.get("left_node_id", 1))), encoder_id(int(bus.get("right_node_id", 2)))


def crc_failures(ids: np.ndarray, dlc: np.ndarray, data: np.ndarray) -> np.ndarray:
    """Whether each frame's byte 0 is not its E2E Profile 2 CRC (with the codec's tables)."""
    bad = np.zeros(ids.size, dtype=bool)
    for length in np.unique(dlc).tolist():
        if length < 2:
            continue
        rows = np.flatnonzero(dlc == length)
        frames = data[rows]
        counter = frames[:, 1] & 0x0F
        data_id = ((ids[rows] + 16 * counter) & 0xFF).astype(np.uint8)
        # The CRC input is bytes 1 .. length-1, then the data id; the CRC of a message of this
        # length is the XOR of one table per input position (the codec's tables).
        crc = np.full(rows.size, e2e.crc8(bytes(length)), dtype=np.uint8)
        for position in range(length):
            table = np.frombuffer(e2e.byte_table(length, position), dtype=np.uint8)
            byte = frames[:, position + 1] if position < length - 1 else data_id
            crc ^= table[byte]
        bad[rows] = crc != frames[:, 0]
    return bad


@dataclass(frozen=True)
class FrameHealth:
    """Frame loss and E2E rejections, per second of log time from the first cycle."""

    second: np.ndarray
    encoder_missed: np.ndarray
    crc_rejections: np.ndarray
    counter_rejections: np.ndarray


def counter_failures(
    ids: np.ndarray, times_ns: np.ndarray, counters: np.ndarray, cycles: Columns, period_ns: int
) -> np.ndarray:
    """Whether each ENCODER (with a good CRC) is one the daemon's E2E check rejects for its
    counter: not the counter of the cycle it came in (the last logged cycle whose deadline is
    not after it), or a second one from the same driver in that cycle. Frames outside the
    logged cycles (arming, the stop) are not counted: the log does not say their cycle."""
    deadlines = cycles.get("log_time_ns", np.zeros(0, dtype=np.int64))
    if not deadlines.size or "cycle" not in cycles:
        return np.zeros(ids.size, dtype=bool)
    slot = np.searchsorted(deadlines, times_ns, side="right") - 1
    checked = (slot >= 0) & (times_ns < int(deadlines[-1]) + period_ns)
    expected = cycles["cycle"].astype(np.int64)[np.maximum(slot, 0)] & 0x0F
    bad: np.ndarray = checked & (counters != expected)
    good = np.flatnonzero(checked & ~bad)
    # A repeat: the same driver's second accepted-looking frame in one cycle.
    pairs = ids[good] * (1 << 40) + slot[good]
    _, first = np.unique(pairs, return_index=True)
    repeat = np.ones(good.size, dtype=bool)
    repeat[first] = False
    bad[good[repeat]] = True
    return bad


def _encoder_rejection_times(run: RunLog) -> tuple[np.ndarray, np.ndarray]:
    """Log times of the ENCODER frames the E2E check rejects: for their CRC, and (of those
    with a good CRC) for their counter. Computed once per run (an hour at 1 kHz has 7.2
    million of them)."""
    if "encoder_crc_times" in run.derived:
        return run.derived["encoder_crc_times"], run.derived["encoder_counter_times"]
    rx = run.columns(TOPIC_CAN_RX)
    crc_times = counter_times = np.zeros(0, dtype=np.int64)
    if rx.get("log_time_ns", np.zeros(0)).size:
        if "id" not in rx or "dlc" not in rx or TOPIC_CAN_RX not in run.can_data:
            raise UnreadableLog(
                f"{run.path}: {TOPIC_CAN_RX} has no id, dlc and data fields: not the CAN "
                "frames afsmc-hil writes"
            )
        ids = rx["id"].astype(np.int64)
        encoder = np.isin(ids, encoder_ids(run))
        data = run.can_data[TOPIC_CAN_RX][encoder]
        times = np.asarray(rx["log_time_ns"][encoder])
        bad_crc = crc_failures(ids[encoder], rx["dlc"].astype(np.int64)[encoder], data)
        crc_times = times[bad_crc]
        good = ~bad_crc
        bad_counter = counter_failures(
            ids[encoder][good],
            times[good],
            data[good][:, 1].astype(np.int64) & 0x0F,
            run.columns(TOPIC_TIMING),
            round(1e9 / run.rate_hz) if run.rate_hz > 0 else 0,  # NaN: not known
        )
        counter_times = times[good][bad_counter]
    run.derived["encoder_crc_times"] = crc_times
    run.derived["encoder_counter_times"] = counter_times
    return crc_times, counter_times


def _per_second(times_ns: np.ndarray, t0: int, n: int) -> np.ndarray:
    sec = np.clip((times_ns - t0) // 1_000_000_000, 0, n - 1)
    return np.bincount(sec, minlength=n).astype(float)


def frame_health(run: RunLog) -> FrameHealth:
    """Per second of the cycles' span (the timing channel's, else the controller's); frames
    received before the first cycle or after the last count in the first or last second."""
    timing = run.columns(TOPIC_TIMING)
    cycle_times = timing.get("log_time_ns", np.zeros(0, dtype=np.int64))
    if not cycle_times.size:
        cycle_times = run.columns(TOPIC_CONTROLLER).get("log_time_ns", cycle_times)
    t0 = int(cycle_times[0]) if cycle_times.size else 0
    last = int(cycle_times[-1]) if cycle_times.size else t0
    n = max(1, (last - t0) // 1_000_000_000 + 1)
    missed: np.ndarray = np.zeros(n)
    if "encoder_missed" in timing:
        sec = np.clip((timing["log_time_ns"] - t0) // 1_000_000_000, 0, n - 1)
        missed = np.bincount(sec, weights=timing["encoder_missed"], minlength=n)
    crc_times, counter_times = _encoder_rejection_times(run)
    return FrameHealth(
        np.arange(n), missed, _per_second(crc_times, t0, n), _per_second(counter_times, t0, n)
    )


# The counts the daemon's summary record has whole: a record the log dropped takes its
# cycle's misses and frames with it, and leaves the same gap in the cycle numbers as a cycle
# the loop skipped.
_COUNTED_BY_THE_DAEMON = ("overruns", "encoder_misses", "crc_errors", "counter_errors", "log_drops")


# The /afsmc/timing field each of loop_time_figures' keys is computed from, by its first word.
_TIMING_COLUMN = {"jitter": "lateness_us", "compute": "compute_us", "send": "send_us"}


def timing(run: RunLog) -> dict[str, Any]:
    """The demo's "timing" keys: the cycles and percentiles of the logged cycles; the counts
    (overruns, encoder misses, CRC and counter errors, log drops) the daemon's, from its
    summary record, else from the log (gaps in the cycle numbers, the misses logged, the CRC
    and counter failures of the ENCODERs logged, no drops: a drop is a record that never
    reached the file)."""
    cols = run.columns(TOPIC_TIMING)
    late = cols.get("lateness_us", np.zeros(0))
    comp = cols.get("compute_us", np.zeros(0))
    send = cols.get("send_us", np.zeros(0))
    cycle = cols.get("cycle", np.zeros(0))
    skipped = int(np.sum(np.diff(cycle) - 1)) if cycle.size > 1 else 0
    recorded: dict[str, Any] = {}
    if run.summary and run.summary.get("timing"):
        recorded = json.loads(run.summary["timing"])
    logged = {
        "overruns": skipped,
        "encoder_misses": int(np.sum(cols.get("encoder_missed", np.zeros(0)))),
        "crc_errors": int(_encoder_rejection_times(run)[0].size),
        "counter_errors": int(_encoder_rejection_times(run)[1].size),
        "log_drops": 0,
    }
    counts = {
        key: int(recorded[key]) if isinstance(recorded.get(key), int) else logged[key]
        for key in _COUNTED_BY_THE_DAEMON
    }
    loop_times: dict[str, float | None] = dict(loop_time_figures(late, comp, send))
    for key in loop_times:
        # No timing messages under cycles that ran (a log filtered down to some topics), or
        # a log from before the send time was recorded: those figures are not known, not 0.
        if _TIMING_COLUMN[key.split("_")[0]] not in cols:
            loop_times[key] = None
    return {
        "rate_hz": run.rate_hz,
        "cycles": int(late.size),
        "overruns": counts["overruns"],
        **loop_times,
        "encoder_misses": counts["encoder_misses"],
        "crc_errors": counts["crc_errors"],
        "counter_errors": counts["counter_errors"],
        "log_drops": counts["log_drops"],
    }

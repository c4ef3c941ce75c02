"""The figures of a run as a reader sees them: each with its label, its unit and four
significant digits, and a line saying why a figure is not defined.

Pure formatting, no I/O. The demo's table and `afsmc-analyze report` both print from here; their
`--json` keeps every value as computed, in SI units.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from afsmc_hil.core.metrics import Undefined


@dataclass(frozen=True)
class Row:
    """One figure: its JSON key, its label, the unit it is shown in and the scale from the
    JSON's unit to the one shown."""

    key: str
    label: str
    unit: str = ""
    scale: float = 1.0

    @property
    def heading(self) -> str:
        """The label with its unit, e.g. "RMSE [mm]"."""
        return f"{self.label} [{self.unit}]" if self.unit else self.label

    def text(self, value: float | None) -> str:
        """The value in the unit shown, e.g. "13.84" ("n/a" when not defined)."""
        return cell(value, self.scale)

    def text_with_unit(self, value: float | None) -> str:
        """The value followed by its unit, e.g. "13.84 mm"."""
        shown = self.text(value)
        return f"{shown} {self.unit}" if self.unit and shown != NOT_DEFINED else shown


NOT_DEFINED = "n/a"

METRIC_ROWS: tuple[Row, ...] = (
    Row("settle_time_s", "settling time", "s"),
    Row("iae_m_s", "IAE", "mm s", 1e3),
    Row("rmse_m", "RMSE", "mm", 1e3),
    Row("steady_rmse_m", "steady RMSE", "mm", 1e3),
    Row("steady_max_error_m", "steady max error", "mm", 1e3),
    Row("steady_max_heading_error_rad", "steady max heading error", "mrad", 1e3),
    Row("torque_tv_per_s", "torque variation (chattering)", "N m/s"),
    Row("run_torque_tv_per_s", "torque variation, whole run", "N m/s"),
    Row("effort_n2m2s", "effort", "N^2 m^2 s"),
    Row("peak_torque_nm", "peak torque", "N m"),
    Row("saturation_fraction", "samples at the torque limit", "%", 100.0),
)
"""Every figure of merit, in the order of `TrackingMetrics`."""

TIMING_ROWS: tuple[Row, ...] = (
    Row("rate_hz", "control rate", "Hz"),
    Row("cycles", "cycles"),
    Row("overruns", "overruns"),
    Row("jitter_p50_us", "wake-up lateness p50", "us"),
    Row("jitter_p99_us", "wake-up lateness p99", "us"),
    Row("jitter_max_us", "wake-up lateness max", "us"),
    Row("compute_p50_us", "compute time p50", "us"),
    Row("compute_p99_us", "compute time p99", "us"),
    Row("send_p50_us", "of it sending, p50", "us"),
    Row("send_p99_us", "of it sending, p99", "us"),
    Row("encoder_misses", "ENCODER frames missed"),
    Row("crc_errors", "ENCODER CRC rejections"),
    Row("counter_errors", "ENCODER counter rejections"),
    Row("log_drops", "log records dropped"),
)
"""The loop's timing and the daemon's counts, in the order of the demo's `"timing"`."""

FRAME_ROWS: tuple[Row, ...] = (
    Row("encoder_missed", "ENCODER frames missed (logged)"),
    Row("crc_rejections", "ENCODER CRC rejections (re-checked)"),
    Row("counter_rejections", "ENCODER counter rejections (re-checked)"),
)
"""The frame health `afsmc-analyze report` finds in the log's CAN frames."""


def cell(value: float | None, scale: float = 1.0) -> str:
    """A figure scaled to the unit shown, to four significant digits; a count as it is;
    "n/a" for one that is not defined (None or NaN)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return NOT_DEFINED
    if isinstance(value, int) and scale == 1.0:
        return str(value)
    return f"{value * scale:.4g}"


def undefined_notes(runs: Mapping[str, Sequence[Undefined]]) -> list[str]:
    """One line per reason a figure is "n/a", e.g. "steady-window figures n/a: the run ended at
    6 s, before the steady window from t = 10 s"; a line about some of several runs names them
    ("n/a for smc, kanayama")."""
    runs_of: dict[tuple[str, str], list[str]] = {}
    for name, entries in runs.items():
        for entry in entries:
            runs_of.setdefault((entry.what, entry.reason), []).append(name)
    lines = []
    for (what, reason), names in runs_of.items():
        which = f" for {', '.join(names)}" if len(names) < len(runs) else ""
        lines.append(f"{what} n/a{which}: {reason}")
    return lines

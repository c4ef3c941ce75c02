"""`afsmc-analyze check`: acceptance bounds on one run; exit 0 when all hold, 1 otherwise.

A run that did not end DONE (a FAULT, or no summary record: the daemon was killed) or whose
log is incomplete fails whatever its bounds, unless `--allow-fault` is given: its figures
cover only part of the run. `--json` prints the verdict as one object (docs/analysis.md), with
the same exit codes.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from afsmc_hil.cli.reporting import Level, Reporter
from afsmc_hil.cli.support import EXIT_USAGE, number_arg

from .errors import AnalysisError, UnreadableLog
from .report import figures_of, open_for_report
from .run_log import RunLog


@dataclass(frozen=True)
class Bound:
    option: str
    section: str
    key: str
    unit: str
    help: str


BOUNDS = (
    Bound("--max-settle-s", "metrics", "settle_time_s", "s", "settling time"),
    Bound("--max-iae-m-s", "metrics", "iae_m_s", "m s", "integral of the position error"),
    Bound("--max-rmse-m", "metrics", "rmse_m", "m", "RMS position error over the run"),
    Bound("--max-steady-error-m", "metrics", "steady_max_error_m", "m", "steady max error"),
    Bound("--max-steady-rmse-m", "metrics", "steady_rmse_m", "m", "steady RMS error"),
    Bound(
        "--max-steady-heading-error-rad",
        "metrics",
        "steady_max_heading_error_rad",
        "rad",
        "steady max heading error",
    ),
    Bound(
        "--max-torque-tv-per-s",
        "metrics",
        "torque_tv_per_s",
        "N m/s",
        "chattering: torque variation per second over the steady window",
    ),
    Bound(
        "--max-run-torque-tv-per-s",
        "metrics",
        "run_torque_tv_per_s",
        "N m/s",
        "torque variation per second over the whole run, start included",
    ),
    Bound("--max-effort-n2m2s", "metrics", "effort_n2m2s", "N² m² s", "control effort"),
    Bound("--max-peak-torque-nm", "metrics", "peak_torque_nm", "N m", "peak torque"),
    Bound("--max-saturation", "metrics", "saturation_fraction", "", "fraction at the limit"),
    Bound("--max-jitter-p50-us", "timing", "jitter_p50_us", "µs", "median wake-up lateness"),
    Bound("--max-jitter-p99-us", "timing", "jitter_p99_us", "µs", "99th pct wake-up lateness"),
    Bound("--max-jitter-us", "timing", "jitter_max_us", "µs", "largest wake-up lateness"),
    Bound("--max-compute-p50-us", "timing", "compute_p50_us", "µs", "median compute time"),
    Bound("--max-compute-p99-us", "timing", "compute_p99_us", "µs", "99th pct compute time"),
    Bound("--max-send-p50-us", "timing", "send_p50_us", "µs", "median time sending, of compute"),
    Bound("--max-send-p99-us", "timing", "send_p99_us", "µs", "99th pct time sending"),
    Bound("--max-overruns", "timing", "overruns", "", "skipped cycles"),
    Bound("--max-encoder-misses", "timing", "encoder_misses", "", "missed ENCODER frames"),
    Bound("--max-crc-errors", "timing", "crc_errors", "", "ENCODER CRC rejections"),
    Bound("--max-counter-errors", "timing", "counter_errors", "", "ENCODER E2E counter rejections"),
    Bound("--max-log-drops", "timing", "log_drops", "", "records the log dropped"),
)
"""An upper bound for every figure of `report` but the rate and the cycle count, which say what
was run rather than how well."""


def _bound_value(text: str) -> float:
    """An argparse type: an upper bound, a number >= 0 (every figure is; inf bounds nothing)."""
    value = number_arg(text)
    if math.isnan(value):
        raise argparse.ArgumentTypeError(f"{text} is not a number: no figure is below it")
    if value < 0:
        raise argparse.ArgumentTypeError(
            f"{text} is below 0, where no figure can be: every one is a size, a time or a count"
        )
    return value


def _dest(bound: Bound) -> str:
    return bound.option.lstrip("-").replace("-", "_")


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("check", help="exit 0 when every given bound holds, else 1")
    p.add_argument("run", type=Path, help="run log (.mcap)")
    for b in BOUNDS:
        p.add_argument(b.option, type=_bound_value, metavar="X", help=f"upper bound on {b.help}")
    p.add_argument(
        "--allow-fault",
        action="store_true",
        help="judge a run that did not end DONE, or whose log is incomplete, on its bounds "
        "alone (by default it fails)",
    )
    p.add_argument(
        "--json", action="store_true", help="print the verdict as one JSON object (same exit codes)"
    )
    p.set_defaults(command=run_command)


def ending_problems(run: RunLog) -> list[str]:
    """Each way the run falls short of a whole run that ended DONE: none for such a run."""
    problems = []
    if run.summary is None:
        problems.append("ended = unknown (no summary record: the run did not end in order)")
    elif "state" not in run.summary:
        # The log writer process closed the file for a daemon that was killed.
        note = run.summary.get("ended") or "a summary record without a state"
        problems.append(f"ended = unknown ({note}: the run did not end in order)")
    elif run.summary.get("state") != "DONE":
        cause = run.summary.get("cause") or "none"
        message = run.summary.get("message")
        problems.append(
            f"ended = {run.summary.get('state', '?')}, not DONE (fault cause: {cause}"
            + (f"; {message}" if message else "")
            + ")"
        )
    if not run.complete:
        problems.append("complete = no (the log was cut short or damaged)")
    return problems


def ending(run: RunLog, allow_fault: bool = False) -> list[tuple[bool, str]]:
    """One (holds, line) for each way the run falls short of a whole run that ended DONE:
    none for such a run. With `allow_fault` the lines are shown but hold."""
    problems = ending_problems(run)
    if allow_fault:
        return [(True, f"ok   {p}, allowed by --allow-fault") for p in problems]
    return [(False, f"FAIL {p}") for p in problems]


@dataclass(frozen=True)
class Verdict:
    """One bound given, the figure it bounds and whether it holds (a missing figure fails)."""

    bound: Bound
    limit: float
    value: float | None  # None: the figure is not defined (never settled, no such channel)

    @property
    def holds(self) -> bool:
        return self.value is not None and self.value <= self.limit

    def line(self) -> str:
        shown = "none" if self.value is None else f"{self.value:.6g}"
        unit = f" {self.bound.unit}" if self.bound.unit else ""
        verdict = "ok  " if self.holds else "FAIL"
        return f"{verdict} {self.bound.key} = {shown}{unit} (bound <= {self.limit:g}{unit})"

    def as_dict(self) -> dict[str, Any]:
        return {
            "key": self.bound.key,
            "section": self.bound.section,
            "value": self.value,
            "bound": self.limit,
            "unit": self.bound.unit,
            "holds": self.holds,
        }


def verdicts(record: dict[str, Any], limits: dict[str, float]) -> list[Verdict]:
    """One verdict per bound given, in the order of BOUNDS."""
    out = []
    for b in BOUNDS:
        limit = limits.get(_dest(b))
        if limit is None:
            continue
        value = record[b.section][b.key]
        known = value is not None and not math.isnan(float(value))
        out.append(Verdict(b, limit, float(value) if known else None))
    return out


def _json_verdict(
    run: RunLog,
    allow_fault: bool,
    problems: list[str],
    results: list[Verdict],
    error: str | None = None,
) -> str:
    """`check --json`: the log, whether the run passes, how it fell short of a whole run that
    ended DONE, each bound's verdict, and the reason there are no figures (or null)."""
    holds = error is None and (allow_fault or not problems) and all(v.holds for v in results)
    return json.dumps(
        {
            "log": str(run.path),
            "holds": holds,
            "ending": [{"problem": p, "allowed": allow_fault} for p in problems],
            "bounds": [v.as_dict() for v in results],
            "error": error,
        }
    )


def run_command(args: argparse.Namespace) -> int:
    reporter = Reporter.for_args("afsmc-analyze check", args)
    limits = {_dest(b): getattr(args, _dest(b)) for b in BOUNDS}
    if all(v is None for v in limits.values()):
        reporter.say(Level.ERROR, "give at least one bound, e.g. --max-settle-s 2")
        return EXIT_USAGE
    # A gate reads only what was written.
    run = open_for_report(args.run, reporter, verify=True, salvage=args.salvage)
    problems = ending_problems(run) if run.tool is None else []
    results = ending(run, args.allow_fault) if run.tool is None else []
    try:
        record = figures_of(run)
    except UnreadableLog:
        raise
    except AnalysisError as exc:
        # No figures (a FAULT before tracking began): how the run ended, then the reason.
        _print_verdict(args, run, problems, [], results, str(exc))
        raise
    given = verdicts(record, {k: v for k, v in limits.items() if v is not None})
    results += [(v.holds, v.line()) for v in given]
    _print_verdict(args, run, problems, given, results)
    return 0 if all(holds for holds, _ in results) else 1


def _print_verdict(
    args: argparse.Namespace,
    run: RunLog,
    problems: list[str],
    given: list[Verdict],
    results: list[tuple[bool, str]],
    error: str | None = None,
) -> None:
    """The verdict on stdout: the JSON object with `--json`, else a line per result."""
    if args.json:
        print(_json_verdict(run, args.allow_fault, problems, given, error))
        return
    for _, line in results:
        print(line)

"""`afsmc-analyze report`: figures of merit, loop timing, frame health and plots of one run."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from afsmc_hil.cli.figures_text import (
    FRAME_ROWS,
    METRIC_ROWS,
    TIMING_ROWS,
    Row,
    undefined_notes,
)
from afsmc_hil.cli.reporting import Reporter
from afsmc_hil.plotting import require_plotting
from afsmc_hil.runlog import (
    TOPIC_CAN_RX,
    TOPIC_CONTROLLER,
    TOPIC_LOG,
    TOPIC_TIMING,
)

from . import figures
from .errors import AnalysisError
from .info import ending_text
from .loading import loss_line, open_run
from .progress import ProgressBar
from .run_log import RunLog

PROG = "afsmc-analyze"
REPORT_TOPICS = (TOPIC_CONTROLLER, TOPIC_TIMING, TOPIC_CAN_RX, TOPIC_LOG)
REPORT_COLUMNS: dict[str, tuple[str, ...]] = {
    TOPIC_TIMING: ("cycle", "lateness_us", "compute_us", "send_us", "encoder_missed"),
    TOPIC_CAN_RX: ("id", "dlc"),
}


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("report", help="figures of merit, timing and plots of one run")
    p.add_argument("run", type=Path, help="run log (.mcap)")
    p.add_argument("--out", type=Path, required=True, help="directory for the report")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.set_defaults(command=run_command)


def open_for_report(
    path: Path, reporter: Reporter, *, verify: bool = False, salvage: bool = False
) -> RunLog:
    return open_run(
        path,
        topics=REPORT_TOPICS,
        wanted=dict(REPORT_COLUMNS),
        verify=verify,
        salvage=salvage,
        reporter=reporter,
    )


def figures_of(run: RunLog) -> dict[str, Any]:
    """The report's figures (the JSON `report --json` prints, without the plots)."""
    return figures_and_notes(run)[0]


def figures_and_notes(
    run: RunLog, s: figures.Samples | None = None
) -> tuple[dict[str, Any], list[str]]:
    """The report's figures, and one line per reason a figure of merit is n/a."""
    s = s or figures.samples(run)
    metrics = figures.metrics(run, s)
    health = figures.frame_health(run)
    record = {
        "scenario": run.scenario,
        "controller": run.controller,
        "metrics": metrics.as_dict(),
        "timing": figures.timing(run),
        "frames": {
            "encoder_missed": int(health.encoder_missed.sum()),
            "crc_rejections": int(health.crc_rejections.sum()),
            "counter_rejections": int(health.counter_rejections.sum()),
        },
        "complete": run.complete,
        "ended": run.summary.get("state") if run.summary is not None else None,
        "log": str(run.path),
    }
    notes = undefined_notes({run.controller: figures.undefined(run, metrics, s)})
    return record, notes


def _rows_table(rows: tuple[Row, ...], values: dict[str, Any]) -> list[str]:
    """A Markdown table of figures with their units, and the JSON key of each."""
    lines = ["| figure | value | key |", "| --- | --- | --- |"]
    lines += [f"| {r.label} | {r.text_with_unit(values.get(r.key))} | `{r.key}` |" for r in rows]
    return lines


def _page(
    run: RunLog, record: dict[str, Any], notes: list[str], images: list[Path], has_true: bool
) -> str:
    compute = run.run_info.get("compute_time")
    lines = [
        f"# Run report: {run.scenario}, {run.controller}",
        "",
        f"Log `{run.path}`, {run.rate_hz:g} Hz, clock {run.run_info.get('clock', '?')}; "
        f"pose for the metrics: {'true pose' if has_true else 'estimate'}.",
        "",
    ]
    ended = ending_text(run)
    lines += [f"Ended: {ended}." if record["ended"] == "DONE" else f"**Ended: {ended}.**", ""]
    loss = loss_line(run)
    if loss:
        lines += [f"**{loss}**", ""]
    lines += ["## Metrics", "", *_rows_table(METRIC_ROWS, record["metrics"]), ""]
    lines += [f"{note}." for note in notes] + ([""] if notes else [])
    lines += ["## Timing", ""]
    if compute is not None:
        lines += [f"Compute time: {compute}.", ""]
    lines += [*_rows_table(TIMING_ROWS, record["timing"]), ""]
    lines += ["## Frames", "", *_rows_table(FRAME_ROWS, record["frames"]), ""]
    lines += ["## Plots", ""]
    lines += [f"![{p.stem}]({p.name})" for p in images]
    return "\n".join(lines) + "\n"


def _draw(run: RunLog, s: figures.Samples, out: Path, reporter: Reporter) -> list[Path]:
    """The report's plots, with a progress bar of its own on a terminal: drawing them takes
    longer than reading the log."""
    from . import plots  # matplotlib, an extra: loaded only to draw (afsmc_hil.plotting)

    runs = [(run.controller, s)]
    title = f"{run.scenario}: {run.controller}"
    draws: list[Callable[[], Path | None]] = [
        partial(plots.trajectory, runs, out / "trajectory.png", title),
        partial(plots.tracking, runs, 0, out / "tracking_x.png"),
        partial(plots.tracking, runs, 1, out / "tracking_y.png"),
        partial(plots.errors, runs, out / "errors.png"),
        partial(plots.torques, runs, out / "torques.png"),
        partial(plots.internals, run, out / "internals.png"),
        partial(plots.lateness_histogram, run, out / "lateness.png"),
        partial(plots.frame_health, figures.frame_health(run), out / "frames.png"),
    ]
    progress = ProgressBar(f"plotting {run.path.name}", reporter)
    images = []
    try:
        progress(0, len(draws))
        for done, draw in enumerate(draws, 1):
            image = draw()
            if image is not None:  # a controller without internals has no internals plot
                images.append(image)
            progress(done, len(draws))
    finally:
        progress.end()
    return images


def write_report(run: RunLog, out: Path, reporter: Reporter) -> tuple[dict[str, Any], list[str]]:
    """Write report.md, report.json and the plots to `out`; the figures (with the plots'
    paths) and one line per reason a figure of merit is n/a."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AnalysisError(f"{out}: cannot create the report directory ({exc})") from exc
    s = figures.samples(run)
    record, notes = figures_and_notes(run, s)
    images = _draw(run, s, out, reporter)
    (out / "report.json").write_text(json.dumps(record, indent=2) + "\n")
    (out / "report.md").write_text(_page(run, record, notes, images, s.has_true))
    record["plots"] = [str(p) for p in images]
    return record, notes


def run_command(args: argparse.Namespace) -> int:
    require_plotting("report")
    reporter = Reporter.for_args(PROG, args)
    run = open_for_report(args.run, reporter, salvage=args.salvage)
    record, notes = write_report(run, args.out, reporter)
    if args.json:
        print(json.dumps(record))
        return 0
    print(f"report written to {args.out / 'report.md'}")
    print(f"  ended: {ending_text(run)}")
    width = max(len(row.heading) for row in METRIC_ROWS)
    for row in METRIC_ROWS:
        print(f"  {row.heading:<{width}}  {row.text(record['metrics'][row.key])}")
    for note in notes:
        print(f"  {note}")
    return 0

"""`afsmc-analyze report`: figures of merit, loop timing, frame health and plots of one run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from afsmc_hil.runlog import (
    TOPIC_CAN_RX,
    TOPIC_CONTROLLER,
    TOPIC_LOG,
    TOPIC_TIMING,
)

from . import figures, plots
from .errors import AnalysisError
from .info import ending_text
from .loading import loss_line, open_run
from .run_log import RunLog

REPORT_TOPICS = (TOPIC_CONTROLLER, TOPIC_TIMING, TOPIC_CAN_RX, TOPIC_LOG)
REPORT_COLUMNS: dict[str, tuple[str, ...]] = {
    TOPIC_TIMING: ("cycle", "lateness_us", "compute_us", "encoder_missed"),
    TOPIC_CAN_RX: ("id", "dlc"),
}


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("report", help="figures of merit, timing and plots of one run")
    p.add_argument("run", type=Path, help="run log (.mcap)")
    p.add_argument("--out", type=Path, required=True, help="directory for the report")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.set_defaults(command=run_command)


def open_for_report(path: Path, *, verify: bool = False, salvage: bool = False) -> RunLog:
    return open_run(
        path, topics=REPORT_TOPICS, wanted=dict(REPORT_COLUMNS), verify=verify, salvage=salvage
    )


def figures_of(run: RunLog) -> dict[str, Any]:
    s = figures.samples(run)
    health = figures.frame_health(run)
    return {
        "scenario": run.scenario,
        "controller": run.controller,
        "metrics": figures.metrics(run, s).as_dict(),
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


def _page(run: RunLog, record: dict[str, Any], images: list[Path]) -> str:
    lines = [
        f"# Run report: {run.scenario}, {run.controller}",
        "",
        f"Log `{run.path}`, {run.rate_hz:g} Hz, clock {run.run_info.get('clock', '?')}; "
        f"pose for the metrics: {'true pose' if figures.samples(run).has_true else 'estimate'}.",
        "",
    ]
    ended = ending_text(run)
    lines += [f"Ended: {ended}." if record["ended"] == "DONE" else f"**Ended: {ended}.**", ""]
    loss = loss_line(run)
    if loss:
        lines += [f"**{loss}**", ""]
    for section in ("metrics", "timing", "frames"):
        lines += [f"## {section.capitalize()}", "", "| figure | value |", "| --- | --- |"]
        lines += [f"| `{k}` | {v} |" for k, v in record[section].items()]
        lines.append("")
    lines += ["## Plots", ""]
    lines += [f"![{p.stem}]({p.name})" for p in images]
    return "\n".join(lines) + "\n"


def write_report(run: RunLog, out: Path) -> dict[str, Any]:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AnalysisError(f"{out}: cannot create the report directory ({exc})") from exc
    record = figures_of(run)
    s = figures.samples(run)
    runs = [(run.controller, s)]
    title = f"{run.scenario}: {run.controller}"
    images = [
        plots.trajectory(runs, out / "trajectory.png", title),
        plots.tracking(runs, 0, out / "tracking_x.png"),
        plots.tracking(runs, 1, out / "tracking_y.png"),
        plots.errors(runs, out / "errors.png"),
        plots.torques(runs, out / "torques.png"),
    ]
    internal = plots.internals(run, out / "internals.png")
    if internal is not None:
        images.append(internal)
    images.append(plots.lateness_histogram(run, out / "lateness.png"))
    images.append(plots.frame_health(figures.frame_health(run), out / "frames.png"))
    (out / "report.json").write_text(json.dumps(record, indent=2) + "\n")
    (out / "report.md").write_text(_page(run, record, images))
    record["plots"] = [str(p) for p in images]
    return record


def run_command(args: argparse.Namespace) -> int:
    run = open_for_report(args.run, salvage=args.salvage)
    record = write_report(run, args.out)
    if args.json:
        print(json.dumps(record))
    else:
        print(f"report written to {args.out / 'report.md'}")
        print(f"  ended: {ending_text(run)}")
        for key, value in record["metrics"].items():
            print(f"  {key:<30} {value}")
    return 0

"""Opening a run log for a command: progress bar and the report of what a cut file lost."""

from __future__ import annotations

import sys
from collections.abc import Collection
from datetime import UTC, datetime
from pathlib import Path

from .progress import ProgressBar
from .run_log import ALL_TOPICS, RunLog, read_run_log


def loss_line(run: RunLog) -> str | None:
    """One line on what a file cut short lost; None for a complete file."""
    if run.complete or run.loss is None:
        return None
    loss = run.loss
    text = (
        f"{run.path}: incomplete file, read up to its last complete record; "
        f"{loss.bytes_lost} bytes lost"
    )
    if loss.start_ns is not None and loss.end_ns is not None:
        span_s = (loss.end_ns - loss.start_ns) / 1e9
        start = datetime.fromtimestamp(loss.start_ns / 1e9, UTC).strftime("%H:%M:%S.%f")[:-3]
        text += f" (a chunk of {span_s:.3f} s of messages from {start} UTC on)"
    return text


def open_run(
    path: Path,
    *,
    topics: Collection[str] = ALL_TOPICS,
    wanted: dict[str, Collection[str]] | None = None,
    exact: bool = False,
    verify: bool = False,
    file_order: bool = False,
) -> RunLog:
    progress = ProgressBar(f"reading {path.name}")
    try:
        run = read_run_log(
            path,
            topics=topics,
            wanted=wanted,
            exact=exact,
            verify=verify,
            file_order=file_order,
            progress=progress,
        )
    finally:
        progress.end()  # an error then starts a line of its own, not after the bar
    line = loss_line(run)
    if line is not None:
        print(line, file=sys.stderr)
    return run

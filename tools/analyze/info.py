"""`afsmc-analyze info`: what a run log holds, in a few lines."""

from __future__ import annotations

import argparse
from pathlib import Path

from afsmc_hil.runlog import TOPIC_CONTROLLER, TOPIC_LOG

from .loading import loss_line, open_run
from .run_log import RunLog

_LEVELS = {1: "DEBUG", 2: "INFO", 3: "WARNING", 4: "ERROR", 5: "FATAL"}


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("info", help="duration, rate, channels, state changes and faults")
    p.add_argument("run", type=Path, help="run log (.mcap)")
    p.set_defaults(command=run_command)


def describe(run: RunLog) -> list[str]:
    """What `info` prints: a daemon run's controller, rate and ending, or a tool's command."""
    if run.tool is not None:
        return _describe_tool_log(run, run.tool)
    ctrl = run.columns(TOPIC_CONTROLLER)
    times = ctrl.get("log_time_ns")
    duration = (int(times[-1]) - int(times[0])) / 1e9 if times is not None and times.size else 0.0
    lines = [
        f"file:        {run.path} ({run.file_size} bytes)",
        f"complete:    {'yes' if run.complete else 'no'}",
        f"controller:  {run.controller}",
        f"scenario:    {run.scenario}",
        f"rate:        {run.rate_hz:g} Hz, clock {run.run_info.get('clock', '?')}",
        f"on emulator: {run.run_info.get('on_emulator', '?')}",
        f"duration:    {duration:.3f} s of RUNNING cycles",
        "channels:",
    ]
    lines += _channels_and_lines(run, "state changes and faults:")
    lines.append(f"ended:       {ending_text(run)}")
    loss = loss_line(run)
    if loss is not None:
        lines.append(loss)
    return lines


def ending_text(run: RunLog) -> str:
    """How the run ended, from its summary record: e.g. "DONE (fault cause: none)"."""
    if run.summary is not None and "state" in run.summary:
        cause = run.summary.get("cause") or "none"
        return f"{run.summary['state']} (fault cause: {cause})"
    if run.summary is not None:
        # The writer process closed the file for a daemon that was killed: its reason.
        return f"unknown ({_writer_note(run.summary)})"
    return "no summary record (the run did not end in order)"


def _writer_note(summary: dict[str, str]) -> str:
    """What a summary record without a state says instead (the log writer's reason)."""
    return summary.get("ended") or "a summary record without a state"


def _channels_and_lines(run: RunLog, heading: str) -> list[str]:
    lines = [f"  {topic:<24} {count:>10} messages" for topic, count in run.message_counts.items()]
    lines.append(heading)
    for line in run.log_lines:
        rel = (line.t_ns - run.log_lines[0].t_ns) / 1e9
        level = _LEVELS.get(line.level, str(line.level))
        lines.append(f"  {rel:9.3f} s {level:<7} {line.name}: {line.message}")
    return lines


def _describe_tool_log(run: RunLog, tool: str) -> list[str]:
    """A log a tool such as afsmc-bringup wrote: its frames and what it said, no control run
    (so no summary record, which only a daemon run writes)."""
    lines = [
        f"file:        {run.path} ({run.file_size} bytes)",
        f"complete:    {'yes' if run.complete else 'no'}",
        f"written by:  {tool}, not a control run",
        f"command:     {run.run_info.get('command', '?')}",
        "channels:",
    ]
    lines += _channels_and_lines(run, f"what {tool} said:")
    lines.append(f"ended:       {'closed in order' if run.complete else 'cut short'}")
    loss = loss_line(run)
    if loss is not None:
        lines.append(loss)
    return lines


def run_command(args: argparse.Namespace) -> int:
    run = open_run(
        args.run,
        topics=(TOPIC_CONTROLLER, TOPIC_LOG),
        wanted={TOPIC_CONTROLLER: ()},
        salvage=args.salvage,
    )
    print("\n".join(describe(run)))
    return 0

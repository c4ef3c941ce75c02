"""Fixtures of the emulator tests: every test fails if it leaves a thread, a child process, a
python-can virtual bus or an open file descriptor behind."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from can.interfaces import virtual


@pytest.fixture(autouse=True)
def _no_leaks() -> Iterator[None]:
    threads_before = set(threading.enumerate())
    children_before = _child_pids()
    channels_before = set(virtual.channels)
    fds_before = _open_fds()
    yield
    leaks = []
    threads = [t.name for t in threading.enumerate() if t not in threads_before]
    if threads:
        leaks.append(f"threads {threads}")
    children = sorted(_child_pids() - children_before)
    if children:
        leaks.append(f"child processes {children}")
    channels = sorted(str(c) for c in set(virtual.channels) - channels_before)
    if channels:
        leaks.append(f"virtual CAN channels {channels}")
    fds = sorted(_open_fds() - fds_before)
    if fds:
        leaks.append(f"file descriptors {fds}")
    if leaks:
        pytest.fail("the test left " + ", ".join(leaks))


def _child_pids() -> set[int]:
    """Live (not zombie) processes whose parent is this one, from /proc."""
    children = set()
    me = os.getpid()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        state, parent = stat[stat.rindex(")") + 2 :].split()[:2]
        if int(parent) == me and state != "Z":
            children.add(int(entry.name))
    return children


def _open_fds() -> set[str]:
    """Open descriptors of this process, by number and target (pipes and ptys included)."""
    found = set()
    for entry in Path("/proc/self/fd").iterdir():
        try:
            found.add(f"{entry.name} -> {os.readlink(entry)}")
        except OSError:
            continue  # the descriptor listing itself
    return found

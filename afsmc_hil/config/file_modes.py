"""Files every user of the machine can change: writable by all, or in a folder writable by all.

A config file sets the torque limit and the drivers' watchdog; one that any user can write (mode
o+w), or that sits in a folder any user can write without the sticky bit (where anyone can put
another file in its place), hands those to every account on the robot. `open_to_everyone` says
so in one line, for the programs to warn or refuse (`afsmc-hil run` under systemd).
"""

from __future__ import annotations

import os
import stat
from collections.abc import Mapping
from pathlib import Path

SERVICE_MANAGER_VARIABLES = ("INVOCATION_ID", "NOTIFY_SOCKET")
"""What systemd sets in the environment of every service it starts (NOTIFY_SOCKET for
Type=notify, as afsmc-hil.service is; INVOCATION_ID for any)."""


def under_service_manager(environ: Mapping[str, str] = os.environ) -> bool:
    """Whether the process runs as a systemd service: no one reads its warnings as it starts."""
    return any(environ.get(name) for name in SERVICE_MANAGER_VARIABLES)


def open_to_everyone(path: Path, *, lets_anyone: str) -> str | None:
    """A line saying that every user of this machine can change the file `path`, and so
    `lets_anyone` (what the file sets, e.g. "change the torque limit"), or None when not.

    The folders looked at are those above the path as given and above the file its symbolic
    links lead to. A file or folder that cannot be looked at is not reported: reading the
    file is what fails then, with its own message.
    """
    mode = _mode(path)
    if mode is not None and mode & stat.S_IWOTH:
        return (
            f"{path} is writable by every user (mode {stat.S_IMODE(mode):04o}): anyone on this "
            f"machine can {lets_anyone}; chmod o-w it"
        )
    for folder in _folders_above(path):
        mode = _mode(folder)
        # The sticky bit (/tmp) keeps others from renaming or removing a file they do not own.
        if mode is not None and mode & stat.S_IWOTH and not mode & stat.S_ISVTX:
            return (
                f"{folder}, a folder above {path}, is writable by every user (mode "
                f"{stat.S_IMODE(mode):04o}): anyone on this machine can put another file in "
                f"its place and {lets_anyone}; chmod o-w {folder}"
            )
    return None


def _mode(path: Path) -> int | None:
    try:
        return os.stat(path).st_mode
    except OSError:
        return None


def _folders_above(path: Path) -> list[Path]:
    """The folders above `path`, nearest first: those of the path as given, then those of the
    path its symbolic links lead to that are not among them."""
    folders = list(path.absolute().parents)
    try:
        resolved = path.resolve()
    except (OSError, RuntimeError):  # a loop of symbolic links
        return folders
    folders += [folder for folder in resolved.parents if folder not in folders]
    return folders

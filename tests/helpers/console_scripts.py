"""The console scripts of this project, as installed next to the interpreter that runs the
tests."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

BIN = Path(sys.executable).parent
"""Where the project's console scripts are installed."""


def script(name: str) -> str:
    """The path of console script `name`; fails the test if it is not installed."""
    found = shutil.which(name, path=str(BIN))
    assert found is not None, f"{name} is not installed next to {sys.executable}"
    return found

"""placeholder"""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(commands: Any, parent: argparse.ArgumentParser) -> None:
    pass

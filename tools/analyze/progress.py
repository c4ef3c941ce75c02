"""A one-line progress bar on stderr, drawn only when stderr is a terminal."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """Call with (done, total); redraws at most ten times a second. `end` finishes the line
    of a bar left part-way (the reading failed), so that what follows starts a line."""

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty()
        self.label = label
        self.width = width
        self._last_draw_s = 0.0
        self._line_open = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        now_s = time.monotonic()
        if done < total and now_s - self._last_draw_s < 0.1:
            return
        self._last_draw_s = now_s
        fraction = done / total if total else 1.0
        filled = int(fraction * self.width)
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {fraction * 100:5.1f}%")
        self._line_open = done < total
        if not self._line_open:
            self.stream.write("\n")
        self.stream.flush()

    def end(self) -> None:
        if self._line_open:
            self._line_open = False
            self.stream.write("\n")
            self.stream.flush()

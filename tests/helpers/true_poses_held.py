"""A transport that holds the emulator's TRUE_POSE frames back for some cycles, as a stalled
emulator or a slow bus would deliver them late."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from firmware_protocol import SYNC_ID, TRUE_POSE_ID, Frame


class TruePosesHeld:
    """The daemon's transport, with the TRUE_POSEs of the cycles `held(syncs)` says held back
    until the SYNC after which `released(syncs)` says, in order (`syncs`: SYNCs sent so far)."""

    def __init__(
        self,
        inner: Any,
        held: Callable[[int], bool] = lambda syncs: True,
        released: Callable[[int], bool] = lambda syncs: True,
    ) -> None:
        self.inner = inner
        self.held_in, self.released_at = held, released
        self.rejected = 0
        self.syncs = 0
        self.held: list[Frame] = []
        self.due: list[Frame] = []

    def send(self, frame: Frame) -> None:
        if frame.arbitration_id == SYNC_ID:
            self.syncs += 1
            if self.released_at(self.syncs):
                self.due, self.held = self.due + self.held, []
        self.inner.send(frame)

    def recv(self, timeout_s: float | None) -> Frame | None:
        if self.due:
            return self.due.pop(0)
        while True:
            frame: Frame | None = self.inner.recv(timeout_s)
            if (
                frame is None
                or frame.arbitration_id != TRUE_POSE_ID
                or not self.held_in(self.syncs)
            ):
                return frame
            self.held.append(frame)

    def close(self) -> None:
        self.inner.close()

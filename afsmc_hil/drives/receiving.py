"""How long a receive waits, and what time a frame is logged at: on the wall clock, or in
lockstep with the emulator.

On the wall clock a frame is due by a time (the end of the receive window, the end of a wait),
and silence until then only means the frame has not come yet. In lockstep no time passes while
the loop waits: the peer answers within a short wall-clock bound or not at all, so silence is
final, and every frame of a cycle is logged at the cycle's wake-up time.
"""

from __future__ import annotations

from typing import Protocol

from afsmc_hil.daemon.clock import Clock

WAIT_SLICE_S = 0.05
"""The longest one receive of a wait on the wall clock blocks: a requested stop is seen this
soon."""


class Receiving(Protocol):
    """The clock's side of receiving."""

    silence_is_final: bool
    """True when a receive that got nothing means nothing more will come (lockstep)."""

    def window_timeout_s(self, end_ns: int) -> float | None:
        """How long the next receive of a cycle may wait for frames due by `end_ns`; None
        once there is no time left."""
        ...

    def wait_timeout_s(self, remaining_s: float) -> float:
        """How long one receive of a wait with `remaining_s` left may block."""
        ...

    def stamp_ns(self, wake_ns: int) -> int:
        """The log time of a frame received in the cycle that woke at `wake_ns`."""
        ...


class OnTheWallClock:
    """Frames are due by a time on the clock, and logged when they arrive."""

    silence_is_final = False

    def __init__(self, clock: Clock) -> None:
        self.clock = clock

    def window_timeout_s(self, end_ns: int) -> float | None:
        remaining_s = (end_ns - self.clock.now_ns()) / 1e9
        return remaining_s if remaining_s > 0 else None

    def wait_timeout_s(self, remaining_s: float) -> float:
        return min(remaining_s, WAIT_SLICE_S)

    def stamp_ns(self, wake_ns: int) -> int:
        return self.clock.now_ns()


class InLockstep:
    """The peer answers within `reply_timeout_s` of wall time, or not at all."""

    silence_is_final = True

    def __init__(self, reply_timeout_s: float) -> None:
        self.reply_timeout_s = reply_timeout_s

    def window_timeout_s(self, end_ns: int) -> float | None:
        return self.reply_timeout_s

    def wait_timeout_s(self, remaining_s: float) -> float:
        return min(remaining_s, self.reply_timeout_s)

    def stamp_ns(self, wake_ns: int) -> int:
        return wake_ns


def receiving_for(clock: Clock, reply_timeout_s: float) -> Receiving:
    """The strategy of `clock`: the wall clock's, or lockstep's with `reply_timeout_s`."""
    return OnTheWallClock(clock) if clock.realtime else InLockstep(reply_timeout_s)

"""Clocks for the control loop: the monotonic wall clock, or a lockstep clock for simulation.

The loop asks a clock for the time and sleeps until an absolute deadline; it never sleeps for
"a period". The same loop code runs on both clocks: on the robot the monotonic clock waits for
real, in simulation the lockstep clock jumps straight to the deadline, so a 20 s scenario runs
in a fraction of a second and is fully deterministic.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import time
from typing import Protocol

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_EINTR = errno.EINTR


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_clock_nanosleep() -> ctypes._CFuncPtr | None:  # type: ignore[name-defined]
    """libc's clock_nanosleep, or None where there is none (then time.sleep is used)."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        func = ctypes.CDLL(name, use_errno=True).clock_nanosleep
    except (OSError, AttributeError):
        return None
    func.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    func.restype = ctypes.c_int
    return func


class Clock(Protocol):
    """What the loop needs from a clock."""

    #: True when time passes by itself (the loop must then hold deadlines for real).
    realtime: bool
    #: True when time passes whether or not the loop moves it: what a bus queued before the
    #: loop looked may then be old. A simulated clock stands still until the loop sleeps.
    free_running: bool

    def now_ns(self) -> int:
        """The current time in nanoseconds on this clock's time line."""
        ...

    def sleep_until(self, deadline_ns: int) -> None:
        """Return at (or as soon as possible after) the absolute time `deadline_ns`."""
        ...


class MonotonicClock:
    """CLOCK_MONOTONIC with absolute-deadline sleeps (clock_nanosleep with TIMER_ABSTIME).

    An absolute deadline cannot drift: a late wake-up does not push the next deadline back.
    ctypes releases the GIL for the call, so other threads run while the loop sleeps.
    """

    realtime = True
    free_running = True

    def __init__(self) -> None:
        self._nanosleep = _load_clock_nanosleep()
        self._spec = _Timespec()

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        if self._nanosleep is None:
            remaining_ns = deadline_ns - time.monotonic_ns()
            if remaining_ns > 0:
                time.sleep(remaining_ns / 1e9)
            return
        spec = self._spec
        spec.tv_sec, spec.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        # A signal ends the sleep early with EINTR; its Python handler runs as soon as the call
        # returns (it only sets flags the loop reads at its next cycle), then sleep on.
        while self._nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(spec), None) == _EINTR:
            pass

    def spin_until(self, deadline_ns: int) -> None:
        """Busy-wait until `deadline_ns` (the loop's optional last stretch before a deadline)."""
        now_ns = time.monotonic_ns
        while now_ns() < deadline_ns:
            pass


def wait_until(clock: Clock, deadline_ns: int, spin_ns: int = 0, min_sleep_ns: int = 0) -> None:
    """Sleep on `clock` until `deadline_ns`; with `spin_ns` > 0, on a clock that can spin, sleep
    until that much before it and busy-wait the rest, but sleep `min_sleep_ns` first in any case
    (or to the deadline, if that is nearer).

    A timer wake-up is late by the machine's scheduling latency; a spin ends within one clock
    read of the deadline, unless the sleep itself woke later than that. The sleep that always
    comes first keeps a SCHED_FIFO loop that spins within the kernel's real-time limit, which
    stops such a task for the rest of a second once it has run 95 % of it. A clock whose time
    does not pass by itself (no `spin_until`) just sleeps to the deadline.
    """
    spin = getattr(clock, "spin_until", None) if spin_ns > 0 else None
    if spin is None:
        clock.sleep_until(deadline_ns)
        return
    earliest_ns = min(deadline_ns, clock.now_ns() + min_sleep_ns) if min_sleep_ns > 0 else 0
    clock.sleep_until(max(deadline_ns - spin_ns, earliest_ns))
    spin(deadline_ns)


class LockstepClock:
    """Simulated time that advances only when the loop sleeps: each sleep jumps to its deadline.

    Nothing here reads the wall clock, so a run is a pure function of its inputs and seed.
    """

    realtime = False
    free_running = False

    def __init__(self, start_ns: int = 0) -> None:
        self._now_ns = start_ns

    def now_ns(self) -> int:
        return self._now_ns

    def sleep_until(self, deadline_ns: int) -> None:
        if deadline_ns > self._now_ns:
            self._now_ns = deadline_ns

    def advance_ns(self, delta_ns: int) -> None:
        """Let simulated time pass inside a cycle (e.g. the modelled compute time)."""
        if delta_ns < 0:
            raise ValueError(f"a lockstep clock cannot go back in time (delta {delta_ns} ns)")
        self._now_ns += delta_ns

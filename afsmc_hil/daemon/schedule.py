"""The deadlines of a fixed-rate loop: absolute, never drifting, skipped after an overrun.

Cycle k is due at t0 + k * period on the loop's clock. A loop that finishes a cycle after the
next deadline does not burst to catch up: it skips to the next deadline still ahead, and one
further when the wire's cycle counter would then repeat the last cycle's (a skip of a multiple
of its modulus: the drives reject a repeated counter).
"""

from __future__ import annotations

from afsmc_hil.daemon.clock import Clock, wait_until


class CycleSchedule:
    """The deadlines of cycle 0, 1, ... from the first `start()`."""

    def __init__(
        self,
        clock: Clock,
        period_ns: int,
        *,
        counter_modulus: int = 0,
        spin_ns: int = 0,
        min_sleep_ns: int = 0,
    ) -> None:
        self.clock = clock
        self.period_ns = period_ns
        self.counter_modulus = counter_modulus
        self.spin_ns = spin_ns
        self.min_sleep_ns = min_sleep_ns
        self.t0_ns = 0

    def start(self) -> None:
        self.t0_ns = self.clock.now_ns()

    def deadline_ns(self, cycle: int) -> int:
        return self.t0_ns + cycle * self.period_ns

    def wait(self, cycle: int) -> tuple[int, int]:
        """Sleep (and spin) until the cycle's deadline: the deadline and the wake-up time."""
        deadline = self.t0_ns + cycle * self.period_ns
        wait_until(self.clock, deadline, self.spin_ns, self.min_sleep_ns)
        return deadline, self.clock.now_ns()

    def overran(self, deadline_ns: int) -> bool:
        """The cycle due at `deadline_ns` is still running at the next deadline (wall clock
        only: simulated time never runs late)."""
        return self.clock.realtime and self.clock.now_ns() > deadline_ns + self.period_ns

    def next_cycle(self, cycle: int) -> tuple[int, int]:
        """The cycle to run after `cycle`, and how many deadlines were skipped to get there."""
        following = cycle + 1
        now = self.clock.now_ns()
        if now <= self.t0_ns + following * self.period_ns:
            return following, 0
        behind = (now - self.t0_ns) // self.period_ns + 1
        modulus = self.counter_modulus
        if modulus and (behind - cycle) % modulus == 0:
            # The counter would repeat the last cycle's, and a repeated counter is rejected,
            # here as by the drives: one deadline more.
            behind += 1
        return behind, behind - following

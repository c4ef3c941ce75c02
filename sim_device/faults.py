"""Fault injection of the emulator: what goes wrong on the bus and in the drivers, and when.

`Faults` (in `afsmc_hil.config.emulation`) is the `[faults]` table of a scenario file (and the
fault flags of `afsmc-sim`); all faults are off by default. `FrameFaults` draws the random ones
(lost and corrupted frames) from a generator seeded by the scenario's seed, so a lockstep run
with faults is as reproducible as one without. Times are emulator times: seconds since the
emulator started, which in lockstep is the virtual time of the SYNC frames (SYNC number k is at
k control periods). A node id names a driver by the node id it was started with
(`--left-node-id`, `--right-node-id`), so a fault follows the driver if the host gives it
another node id. In lockstep the frame faults (lost, corrupted and delayed frames) apply from
the first SYNC on: no virtual time passes before it, so what is exchanged before it (boot
heartbeats, parameter answers) goes through untouched.
"""

from __future__ import annotations

import random

from afsmc_hil.config.emulation import Faults
from firmware_protocol import Frame


class FrameFaults:
    """The random frame faults of `Faults`, drawn from a generator seeded with `seed`.

    Each call draws from the generator only for the knobs that are on, so a run with
    `drop_probability` alone loses the same frames whatever the other knobs are.
    """

    def __init__(self, faults: Faults, seed: int) -> None:
        self._drop = faults.drop_probability
        self._corrupt = faults.corrupt_probability
        self._random = random.Random(seed)
        self.active = self._drop > 0 or self._corrupt > 0
        """Whether `apply` can change anything."""

    def apply(self, frame: Frame) -> tuple[Frame | None, bool]:
        """`(frame as it arrives or None if lost, whether a bit was flipped)`."""
        draw = self._random.random
        if self._drop > 0 and draw() < self._drop:
            return None, False
        if self._corrupt > 0 and draw() < self._corrupt and frame.data:
            bit = self._random.randrange(8 * len(frame.data))
            data = bytearray(frame.data)
            data[bit >> 3] ^= 1 << (bit & 7)
            return Frame(frame.arbitration_id, bytes(data)), True
        return frame, False

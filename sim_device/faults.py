"""Fault injection of the emulator: what goes wrong on the bus and in the drivers, and when.

`Faults` is the `[faults]` table of a scenario file (and the fault flags of `afsmc-sim`); all
faults are off by default. `FrameFaults` draws the random ones (lost and corrupted frames) from
a generator seeded by the scenario's seed, so a lockstep run with faults is as reproducible as
one without. Times are emulator times: seconds since the emulator started, which in lockstep is
the virtual time of the SYNC frames (SYNC number k is at k control periods). A node id names a
driver by the node id it was started with (`--left-node-id`, `--right-node-id`), so a fault
follows the driver if the host gives it another node id. In lockstep the frame faults (lost,
corrupted and delayed frames) apply from the first SYNC on: no virtual time passes before it,
so what is exchanged before it (boot heartbeats, parameter answers) goes through untouched.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from afsmc_hil.params import check_params, param
from firmware_protocol import Frame

NO_NODE = 0
"""A node-id knob set to this selects no driver: that fault is off."""


@dataclass(frozen=True)
class Faults:
    """Faults the emulator injects; every knob is off by default."""

    drop_probability: float = param(
        0.0,
        "",
        "chance that each frame the drivers send or receive is lost (TRUE_POSE is never lost)",
        ge=0,
        le=1,
    )
    corrupt_probability: float = param(
        0.0,
        "",
        "chance that one data bit of each frame sent or received is flipped, as if past the "
        "bus's own check (the CAN CRC; on a serial link the flip comes before the CRC-16): only "
        "the E2E check of ENCODER and TORQUE can catch it (TRUE_POSE is never corrupted)",
        ge=0,
        le=1,
    )
    latency_s: float = param(
        0.0,
        "s",
        "delay added to every frame the drivers send; in lockstep a frame waits for the first "
        "SYNC at or after its due time, so replies come ceil(latency_s / period) cycles late",
        ge=0,
        le=1,
    )
    stuck_encoder_node_id: int = param(
        NO_NODE,
        "",
        "driver whose encoder sticks: position frozen, speed 0, no fault raised (0: none)",
        ge=0,
        le=31,
    )
    stuck_encoder_at_s: float = param(0.0, "s", "emulator time the encoder sticks", ge=0)
    reset_node_id: int = param(
        NO_NODE,
        "",
        "driver that resets once, as on REBOOT: unsaved parameters lost, position count back "
        "to 0 (0: none)",
        ge=0,
        le=31,
    )
    reset_at_s: float = param(0.0, "s", "emulator time of the reset", ge=0)
    heartbeat_stop_node_id: int = param(
        NO_NODE,
        "",
        "driver whose HEARTBEAT frames stop while it otherwise works on (0: none)",
        ge=0,
        le=31,
    )
    heartbeat_stop_at_s: float = param(0.0, "s", "emulator time the heartbeats stop", ge=0)
    mute_node_id: int = param(
        NO_NODE,
        "",
        "driver that never answers: no ENCODER and no PARAM_RESPONSE, heartbeats still sent "
        "(0: none)",
        ge=0,
        le=31,
    )

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def node_ids(self) -> dict[str, int]:
        """Knob name -> node id, for the node-id knobs that select a driver."""
        knobs = {
            "stuck_encoder_node_id": self.stuck_encoder_node_id,
            "reset_node_id": self.reset_node_id,
            "heartbeat_stop_node_id": self.heartbeat_stop_node_id,
            "mute_node_id": self.mute_node_id,
        }
        return {name: node_id for name, node_id in knobs.items() if node_id != NO_NODE}

    @property
    def on_frames(self) -> bool:
        """Whether any frame is dropped, corrupted or delayed."""
        return self.drop_probability > 0 or self.corrupt_probability > 0 or self.latency_s > 0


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

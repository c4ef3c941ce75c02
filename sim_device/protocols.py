"""The drive protocols the emulator speaks, by name: its side of `afsmc_hil.drives.PROTOCOLS`.

Each entry makes the emulator of one protocol: the two drivers, as that protocol's firmware
behaves on the bus, over the same robot physics and fault injection. Adding a protocol is an
emulator module and one line here, under the name the daemon's table gives it.
"""

from __future__ import annotations

import threading
from typing import Protocol

from afsmc_hil.transport import Transport
from sim_device.emulator import EmulatorConfig, RobotEmulator


class Emulator(Protocol):
    """What `afsmc-sim` runs: it serves the bus until `stop` is set."""

    def run(self, stop: threading.Event) -> None: ...


class EmulatorFactory(Protocol):
    """An emulator of one protocol on `transport`, in lockstep with the host's SYNC or on the
    wall clock."""

    def __call__(
        self, transport: Transport, config: EmulatorConfig, *, lockstep: bool
    ) -> Emulator: ...


EMULATED_PROTOCOLS: dict[str, EmulatorFactory] = {"afsmc": RobotEmulator}
"""The emulators by protocol name (`--protocol` of afsmc-sim)."""


def emulated_protocol_names() -> tuple[str, ...]:
    return tuple(EMULATED_PROTOCOLS)

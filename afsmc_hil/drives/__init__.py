"""The wheel drives' protocols behind one interface (`afsmc_hil.drives.interface`), by name.

`drives.protocol` in the config (default "afsmc") and `--protocol NAME` on the CLIs select one.
"""

from __future__ import annotations

from afsmc_hil.drives.afsmc import AfsmcDrives, TruePoseSink
from afsmc_hil.drives.interface import DriveContext, DrivePair

PROTOCOLS: dict[str, type[AfsmcDrives]] = {AfsmcDrives.protocol: AfsmcDrives}
"""The drive pair classes by protocol name."""


def protocol_names() -> tuple[str, ...]:
    return tuple(PROTOCOLS)


def make_drives(
    protocol: str, context: DriveContext, true_pose: TruePoseSink | None = None
) -> DrivePair:
    """The drive pair of `protocol` on the context's bus; `true_pose` takes the emulator's
    ground truth where the protocol carries it."""
    try:
        cls = PROTOCOLS[protocol]
    except KeyError:
        raise ValueError(
            f"unknown drive protocol {protocol!r}; known: {', '.join(PROTOCOLS)}"
        ) from None
    return cls(context, true_pose)

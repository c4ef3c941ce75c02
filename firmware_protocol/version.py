"""Protocol version and the compatibility rule between a host and a driver.

Pure computation, no I/O.
"""

from __future__ import annotations

from typing import NamedTuple

from .errors import VersionError


class ProtocolVersion(NamedTuple):
    """``major.minor``: a major change breaks layouts; a minor one only adds (see PROTOCOL.md)."""

    major: int
    minor: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}"


PROTOCOL_VERSION = ProtocolVersion(1, 0)


def is_compatible(driver: ProtocolVersion, host: ProtocolVersion = PROTOCOL_VERSION) -> bool:
    """Whether a host may enable a driver: same major, driver's minor no newer than the host's.

    A driver with a newer minor may send values (fault codes, status bits) the host cannot read.
    """
    return driver.major == host.major and driver.minor <= host.minor


def check_compatible(driver: ProtocolVersion, host: ProtocolVersion = PROTOCOL_VERSION) -> None:
    """Raise VersionError naming both versions unless ``is_compatible(driver, host)``."""
    if not is_compatible(driver, host):
        raise VersionError(
            f"driver speaks protocol {driver}, host speaks {host}: "
            "the major versions must be equal and the driver's minor at most the host's"
        )

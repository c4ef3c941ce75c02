"""Disturbance profiles: the force F_d and torque T_d of control.md section 2 as functions of time.

Pure computation, no I/O, no clock, no globals. A profile is a constant plus a sum of sinusoids,
`constant + sum(amplitude * sin(frequency * t + phase))`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from afsmc_hil.params import check_params, param, section


@dataclass(frozen=True)
class Sine:
    """One sinusoid of a profile; the amplitude has the profile's unit (N or N m)."""

    amplitude: float = param(0.0, "N or N m", "peak value of the sinusoid")
    frequency_rad_s: float = param(0.0, "rad/s", "angular frequency", ge=0)
    phase_rad: float = param(0.0, "rad", "phase at t = 0")

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True)
class DisturbanceProfile:
    """A constant plus sinusoids."""

    constant: float = param(0.0, "N or N m", "constant part")
    sines: tuple[Sine, ...] = param(
        (), "", "sinusoids added to the constant: [{amplitude, frequency_rad_s, phase_rad}, ...]"
    )

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def is_zero(self) -> bool:
        """True when the profile is zero at all times."""
        return self.constant == 0.0 and all(s.amplitude == 0.0 for s in self.sines)

    def value(self, t_s: float) -> float:
        """The profile at time `t_s`."""
        total = self.constant
        for s in self.sines:
            total += s.amplitude * math.sin(s.frequency_rad_s * t_s + s.phase_rad)
        return total


@dataclass(frozen=True)
class Disturbance:
    """The disturbance (F_d, T_d) acting against the drive and the turn (control.md 2)."""

    force_n: DisturbanceProfile = field(
        default_factory=DisturbanceProfile,
        metadata=section("F_d in N, opposing the forward drive: M_v v' + F_d = ..."),
    )
    torque_nm: DisturbanceProfile = field(
        default_factory=DisturbanceProfile,
        metadata=section("T_d in N m, opposing the turning: M_w w' + T_d = ..."),
    )

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def is_zero(self) -> bool:
        """True when there is no disturbance at all."""
        return self.force_n.is_zero and self.torque_nm.is_zero

"""A square path with rounded corners, at constant speed.

Pure computation, no I/O, no clock, no globals. Each side is a straight line and each corner a
quarter circle, so the heading is continuous and the turn rate steps between 0 and v / r where
a corner begins and ends (its derivative there is an impulse, left out: 0 elsewhere).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from afsmc_hil.config.schema import check_params, param
from afsmc_hil.core.references import Reference, ReferenceSample
from afsmc_hil.errors import ConfigError


@dataclass(frozen=True)
class SquareReference(Reference):
    """Counter-clockwise round a square, starting at the middle of its lower side heading +x;
    the defaults start at the origin."""

    name: ClassVar[str] = "square"

    center_x_m: float = param(0.0, "m", "x of the square's centre")
    center_y_m: float = param(0.2, "m", "y of the square's centre")
    side_m: float = param(0.4, "m", "length of a side, corners included", gt=0)
    corner_radius_m: float = param(0.05, "m", "radius of the corners; at most side_m / 2", gt=0)
    speed_m_s: float = param(0.1, "m/s", "forward speed v_r", gt=0)

    # Half the straight part of a side, and the path length of a side with its corner.
    _half_straight_m: float = field(init=False, repr=False, compare=False)
    _side_path_m: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_params(self)
        half_straight = self.side_m / 2.0 - self.corner_radius_m
        if half_straight < 0.0:
            raise ConfigError(
                f"SquareReference.corner_radius_m: expected at most side_m / 2 = "
                f"{self.side_m / 2.0:g}, got {self.corner_radius_m!r}"
            )
        object.__setattr__(self, "_half_straight_m", half_straight)
        object.__setattr__(
            self, "_side_path_m", 2.0 * half_straight + math.pi / 2.0 * self.corner_radius_m
        )

    def sample(self, t_s: float) -> ReferenceSample:
        h, r, v = self._half_straight_m, self.corner_radius_m, self.speed_m_s
        # Path length from the start of the lower side's straight part.
        travelled = v * t_s + h
        sides = math.floor(travelled / self._side_path_m)
        along = travelled - sides * self._side_path_m
        if along < 2.0 * h:
            x, y, heading, w = along - h, -h - r, 0.0, 0.0
        else:
            turned = (along - 2.0 * h) / r
            x, y, heading, w = h + r * math.sin(turned), -h - r * math.cos(turned), turned, v / r
        # The lower side turned by a quarter for each side gone round.
        angle = sides * math.pi / 2.0
        c, s = math.cos(angle), math.sin(angle)
        return ReferenceSample(
            self.center_x_m + c * x - s * y,
            self.center_y_m + s * x + c * y,
            angle + heading,
            v,
            w,
            0.0,
            0.0,
        )

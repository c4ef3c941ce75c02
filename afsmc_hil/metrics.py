"""Figures of merit of a tracking run (control.md section 6), from plain arrays.

Pure computation, no I/O, no clock, no globals. The inputs are the sample times, the robot's
pose, the reference pose and the wheel torques of each control step, so the same function serves
the lockstep demo and the analysis of a run read back from its log. On the emulator the pose is
the true pose; on a robot it is the estimate.

Definitions, with e_A the distance between A and A_r at each sample:

- settling time: the first sample time after which e_A stays below the band (None if e_A is
  not below the band at the last sample), measured from the first sample;
- IAE: the trapezoidal integral of e_A over time;
- RMSE over all samples, and over the steady window (samples at least `steady_start_s` after the
  first), with the steady window's maxima of e_A and of the wrapped heading error |theta_e|;
- chattering: the total variation sum |tau[k+1] - tau[k]| of both wheels, per second of the run
  (compare runs only at equal control rates);
- effort: the integral of tau_R^2 + tau_L^2 with each torque held until the next sample (the
  drivers' zero-order hold), peak |tau|, and the fraction of samples with a wheel at the limit.

Steady-window figures are NaN when the run is shorter than `steady_start_s`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

# A torque within this fraction of the limit counts as at the limit (the limit is a clamp, so
# saturated samples sit on it up to rounding).
_AT_LIMIT_FRACTION = 1.0 - 1e-9


@dataclass(frozen=True)
class TrackingMetrics:
    """The figures of merit of one run; the field names are the demo's JSON keys."""

    settle_time_s: float | None
    iae_m_s: float
    rmse_m: float
    steady_rmse_m: float
    steady_max_error_m: float
    steady_max_heading_error_rad: float
    torque_tv_per_s: float
    effort_n2m2s: float
    peak_torque_nm: float
    saturation_fraction: float

    def as_dict(self) -> dict[str, float | None]:
        """The metrics by name, NaN replaced by None (JSON null)."""
        return {
            key: None if isinstance(value, float) and math.isnan(value) else value
            for key, value in asdict(self).items()
        }


def tracking_metrics(
    *,
    time_s: ArrayLike,
    x_m: ArrayLike,
    y_m: ArrayLike,
    theta_rad: ArrayLike,
    x_ref_m: ArrayLike,
    y_ref_m: ArrayLike,
    theta_ref_rad: ArrayLike,
    tau_right_nm: ArrayLike,
    tau_left_nm: ArrayLike,
    torque_limit_nm: float,
    settle_band_m: float = 0.005,
    steady_start_s: float = 10.0,
) -> TrackingMetrics:
    """The figures of merit of one run from equally long arrays, one entry per control step."""
    t = np.asarray(time_s, dtype=float)
    arrays = [
        np.asarray(a, dtype=float)
        for a in (x_m, y_m, theta_rad, x_ref_m, y_ref_m, theta_ref_rad, tau_right_nm, tau_left_nm)
    ]
    if t.ndim != 1 or t.size < 2:
        raise ValueError("tracking_metrics: time_s must be a 1-D array of at least 2 samples")
    if any(a.shape != t.shape for a in arrays):
        raise ValueError("tracking_metrics: every array must have the shape of time_s")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("tracking_metrics: time_s must increase strictly")
    x, y, theta, x_ref, y_ref, theta_ref, tau_r, tau_l = arrays

    error = np.hypot(x - x_ref, y - y_ref)
    heading_error = np.abs(np.remainder(theta_ref - theta + np.pi, 2.0 * np.pi) - np.pi)
    elapsed = t - t[0]
    duration = float(elapsed[-1])

    outside = np.flatnonzero(error >= settle_band_m)
    if outside.size == 0:
        settle: float | None = 0.0
    elif outside[-1] == t.size - 1:
        settle = None
    else:
        settle = float(elapsed[outside[-1] + 1])

    steady = elapsed >= steady_start_s
    if np.count_nonzero(steady) >= 1:
        steady_rmse = float(np.sqrt(np.mean(error[steady] ** 2)))
        steady_max = float(np.max(error[steady]))
        steady_heading = float(np.max(heading_error[steady]))
    else:
        steady_rmse = steady_max = steady_heading = math.nan

    held_s = np.diff(t)
    torque_sq = tau_r**2 + tau_l**2
    peak = float(max(np.max(np.abs(tau_r)), np.max(np.abs(tau_l))))
    at_limit = np.maximum(np.abs(tau_r), np.abs(tau_l)) >= torque_limit_nm * _AT_LIMIT_FRACTION
    return TrackingMetrics(
        settle_time_s=settle,
        iae_m_s=float(np.sum(0.5 * (error[1:] + error[:-1]) * held_s)),
        rmse_m=float(np.sqrt(np.mean(error**2))),
        steady_rmse_m=steady_rmse,
        steady_max_error_m=steady_max,
        steady_max_heading_error_rad=steady_heading,
        torque_tv_per_s=float(
            (np.sum(np.abs(np.diff(tau_r))) + np.sum(np.abs(np.diff(tau_l)))) / duration
        ),
        effort_n2m2s=float(np.sum(torque_sq[:-1] * held_s)),
        peak_torque_nm=peak,
        saturation_fraction=float(np.mean(at_limit)),
    )

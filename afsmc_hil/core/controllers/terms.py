"""The arithmetic the control laws share: the terms of the look-ahead point and the
computed-torque map with its torque limits (control.md 4.1-4.2 and 4.5).

Pure computation, no I/O, no clock, no globals: plain functions and one plain class of floats,
so that mypyc compiles this module as it is (`make compiled`, docs/performance.md); the
controllers' classes, which users subclass and configure through dataclasses, stay in Python
and call these. The same source runs interpreted where no compiler is there, with the same
results bit for bit (tests/core/test_compiled_core.py).
"""

from __future__ import annotations

import math

from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.core.robot import RobotParams, RobotState


def surfaces(
    b: float, k: float, state: RobotState, reference: ReferenceSample
) -> tuple[float, float, float, float, float, float, float, float, float, float, float, float]:
    """The terms of control.md 4.1-4.2 at the look-ahead point P (`b` ahead of the axle) with
    surface gain `k`: cos and sin of the heading, the drift h of P'' = J (v', w') + h, the
    reference's P'', the error e of P, its rate e' and the surface s = e' + k e, each as
    (x, y): (c, s, h_x, h_y, dd_ref_x, dd_ref_y, e_x, e_y, de_x, de_y, s_x, s_y)."""
    x, y, theta, v, w = state
    x_r, y_r, theta_r, v_r, w_r, dv_r, dw_r = reference
    c, s = math.cos(theta), math.sin(theta)
    c_r, s_r = math.cos(theta_r), math.sin(theta_r)
    # Products shared by several terms below, each rounded once and in the same order as
    # written out in full (-v w s is -(v w) s exactly): the results are the same bits.
    vw, bw = v * w, b * w
    bww = bw * w
    vw_r, bw_r = v_r * w_r, b * w_r
    bww_r = bw_r * w_r
    de_x = (v * c - bw * s) - (v_r * c_r - bw_r * s_r)
    de_y = (v * s + bw * c) - (v_r * s_r + bw_r * c_r)
    e_x = (x + b * c) - (x_r + b * c_r)
    e_y = (y + b * s) - (y_r + b * s_r)
    return (
        c,
        s,
        -vw * s - bww * c,
        vw * c - bww * s,
        c_r * dv_r - b * s_r * dw_r - vw_r * s_r - bww_r * c_r,
        s_r * dv_r + b * c_r * dw_r + vw_r * c_r - bww_r * s_r,
        e_x,
        e_y,
        de_x,
        de_y,
        de_x + k * e_x,
        de_y + k * e_y,
    )


class TorqueMap:
    """Body accelerations to wheel torques through the robot model (control.md 4.5).

    tau_R + tau_L = R (M_v v' - m_c d w^2),  tau_R - tau_L = (R / L) (M_w w' + m_c d w v).

    Limits keep the turning part: with tau_R = f + t and tau_L = f - t (forward part f, turning
    part t), both wheels are within tau_max exactly when |f| + |t| <= tau_max. When that fails,
    t is kept (clamped to tau_max on its own) and f gets what is left, tau_max - |t|. Clamping each
    wheel separately would instead change the difference of the torques, turning the robot off
    its path exactly when the error is largest; keeping t preserves the heading correction and
    only slows the forward motion.
    """

    __slots__ = ("_drive_coupling", "_drive_mass", "_turn_coupling", "_turn_inertia", "limit_nm")

    def __init__(self, robot: RobotParams) -> None:
        r, half_axle = robot.wheel_radius_m, robot.half_axle_m
        coupling = robot.chassis_mass_kg * robot.com_offset_m
        # Halves of the sum and of the difference: the forward and turning parts per wheel.
        self._drive_mass = 0.5 * r * robot.translational_inertia_kg
        self._drive_coupling = 0.5 * r * coupling
        self._turn_inertia = 0.5 * (r / half_axle) * robot.rotational_inertia_kg_m2
        self._turn_coupling = 0.5 * (r / half_axle) * coupling
        self.limit_nm = robot.torque_limit_nm

    def torques(
        self, dv_m_s2: float, dw_rad_s2: float, v_m_s: float, w_rad_s: float
    ) -> tuple[float, float, bool]:
        """(tau_R, tau_L, saturated) that give the body accelerations (v', w') at (v, w)."""
        forward = self._drive_mass * dv_m_s2 - self._drive_coupling * w_rad_s * w_rad_s
        turn = self._turn_inertia * dw_rad_s2 + self._turn_coupling * w_rad_s * v_m_s
        limit = self.limit_nm
        if abs(forward) + abs(turn) <= limit:
            return forward + turn, forward - turn, False
        turn = -limit if turn < -limit else (limit if turn > limit else turn)
        room = limit - abs(turn)
        forward = -room if forward < -room else (room if forward > room else forward)
        right = forward + turn
        left = forward - turn
        # Rounding of forward +- turn may overshoot the limit by an ulp.
        right = -limit if right < -limit else (limit if right > limit else right)
        left = -limit if left < -limit else (limit if left > limit else left)
        return right, left, True

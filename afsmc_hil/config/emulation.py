"""The emulated robot as a scenario gives it: plant, disturbance, measurement noise, faults.

Parameter classes only (values, units, ranges; pure, no I/O): the emulator (`sim_device`) runs
them. They live here, not with the emulator, because a scenario holds them and the daemon reads
scenarios without importing the emulator. How the emulator applies the faults (emulator times,
node ids, lockstep) is said in `sim_device.faults`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from afsmc_hil.config.schema import check_params, param, section

_INT32_MIN = -(1 << 31)
_INT32_MAX = (1 << 31) - 1

NO_NODE = 0
"""A node-id knob of `Faults` set to this selects no driver: that fault is off."""


@dataclass(frozen=True)
class PlantParams:
    """The emulated robot and its drivers; by default the robot of control.md section 1."""

    wheel_radius_m: float = param(0.033, "m", "wheel radius R", gt=0)
    half_axle_m: float = param(0.08, "m", "half the axle length L", gt=0)
    com_offset_m: float = param(
        0.02, "m", "distance d from A forward to the chassis centre of mass", ge=0
    )
    chassis_mass_kg: float = param(1.0, "kg", "chassis mass m_c", gt=0)
    wheel_mass_kg: float = param(0.05, "kg", "mass m_w of one wheel with its motor rotor", ge=0)
    chassis_inertia_kg_m2: float = param(0.01, "kg m^2", "chassis inertia I_c about C", gt=0)
    wheel_inertia_kg_m2: float = param(2.7e-5, "kg m^2", "wheel inertia I_w about its axle", ge=0)
    wheel_diameter_inertia_kg_m2: float = param(
        1.4e-5, "kg m^2", "wheel inertia I_m about a diameter", ge=0
    )
    torque_limit_nm: float = param(0.5, "N m", "torque limit each driver enforces", gt=0)
    encoder_cpr: int = param(4096, "counts", "encoder counts per wheel revolution", gt=0)
    encoder_sign_right: int = param(
        1, "", "+1 if the right encoder counts up when driving forward", choices=(1, -1)
    )
    encoder_sign_left: int = param(
        1, "", "+1 if the left encoder counts up when driving forward", choices=(1, -1)
    )
    encoder_start_counts: int = param(
        0, "counts", "both counters' reading at t = 0", ge=_INT32_MIN, le=_INT32_MAX
    )
    internal_step_s: float = param(
        0.001, "s", "longest RK4 step, whatever the control period", gt=0, le=0.001
    )

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def translational_inertia_kg(self) -> float:
        """M_v = m_c + 2 m_w + 2 I_w / R^2."""
        return (
            self.chassis_mass_kg
            + 2.0 * self.wheel_mass_kg
            + 2.0 * self.wheel_inertia_kg_m2 / self.wheel_radius_m**2
        )

    @property
    def rotational_inertia_kg_m2(self) -> float:
        """M_w = I_c + m_c d^2 + 2 m_w L^2 + 2 I_m + 2 L^2 I_w / R^2."""
        half_axle = self.half_axle_m
        return (
            self.chassis_inertia_kg_m2
            + self.chassis_mass_kg * self.com_offset_m**2
            + 2.0 * self.wheel_mass_kg * half_axle**2
            + 2.0 * self.wheel_diameter_inertia_kg_m2
            + 2.0 * half_axle**2 * self.wheel_inertia_kg_m2 / self.wheel_radius_m**2
        )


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


@dataclass(frozen=True)
class NoiseParams:
    """Gaussian measurement noise of the drivers; zero means an ideal sensor."""

    encoder_counts: float = param(
        0.0, "counts", "standard deviation of the noise on each count reading (rounded)", ge=0
    )
    wheel_speed_rad_s: float = param(
        0.0, "rad/s", "standard deviation of the noise on each reported wheel speed", ge=0
    )

    def __post_init__(self) -> None:
        check_params(self)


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

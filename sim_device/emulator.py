"""The robot emulator: two motor drivers and the robot they move, one peer on a bus.

`RobotEmulator` runs two `DriverFirmware`s (PROTOCOL.md sections 4 to 8) and one `Plant`
(control.md section 2), injects the faults of its `Faults`, and talks only through a
`Transport`, so the daemon and the bring-up tool see it as they would see real drivers.

Two clocks:

- Real time: the plant follows `time.monotonic`, advanced in substeps of at most
  `plant.internal_step_s` (1 ms) whenever something happens (a frame, a heartbeat due, the
  watchdog). A SYNC latches the encoders at the moment it is handled.
- Lockstep: no wall clock anywhere. SYNC number k (from 0) is at virtual time k control periods:
  each SYNC after the first advances the plant by exactly one period, with the torques of the
  last accepted TORQUE frames, before the drivers latch and reply; frames between SYNCs take
  effect at the virtual time of the last SYNC. A run is a function of the frames received and
  the seed.

Fault injection (`Faults`) is the same in both clocks but for one thing: in lockstep no virtual
time passes before the first SYNC, so the frame faults (drop, corrupt, latency) apply from the
first SYNC received on, that one included. What the host and the drivers exchange before it
(the boot heartbeats, the host's parameter writes) goes through at once and untouched: a host
sends its first SYNC only once it has those, and a delayed frame would wait for a SYNC that never
comes. In real time the frame faults apply from power-on.

In both, the plant advances in substeps of at most 1 ms, split at each driver event (watchdog
expiry, heartbeat due, end of BOOT, an injected reset) so that each happens at its own time;
the current loop's first-order lag is evaluated per substep. Each SYNC is answered, in this
order, by the frames of events up to its instant, the two ENCODER frames, and TRUE_POSE (every
k-th SYNC, k = ceil(rate / 200 Hz), so at most 200 frames/s at the configured control rate).

`service()` handles what is there and returns; `run(stop)` loops it; `start()`/`stop()` (or
`with emulator:`) run it in a daemon thread. Bad input is counted and ignored, never raised.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from afsmc_hil.config.emulation import NO_NODE, Disturbance, Faults, NoiseParams, PlantParams
from afsmc_hil.config.scenario import InitialPose
from afsmc_hil.config.schema import check_params, param
from afsmc_hil.errors import ConfigError
from afsmc_hil.transport import Transport, TransportError
from firmware_protocol import (
    COMMAND_ID,
    PARAMETERS,
    SYNC_ID,
    TORQUE_ID,
    Command,
    Frame,
    LengthError,
    ParamId,
    ParamRequest,
    ProtocolError,
    TruePose,
    WheelSide,
)
from firmware_protocol.ids import (
    ENCODER_BASE,
    HEARTBEAT_BASE,
    NODE_ID_MAX,
    NODE_ID_MIN,
    PARAM_REQUEST_BASE,
    PARAM_RESPONSE_BASE,
)
from firmware_protocol.messages import is_protocol_id
from sim_device.driver import NEVER_NS, DriverFirmware, DriverHardware, DriverStatus
from sim_device.faults import FrameFaults
from sim_device.flash import FileFlash, Flash, MemoryFlash
from sim_device.plant import Plant
from sim_device.sensors import encoder_counts

if TYPE_CHECKING:
    from afsmc_hil.config.scenario import Scenario

logger = logging.getLogger(__name__)

_Message = TypeVar("_Message")

TRUE_POSE_MAX_RATE_HZ = 200.0
"""TRUE_POSE is sent at most this often (PROTOCOL.md, TRUE_POSE)."""

_LEFT, _RIGHT = 0, 1
_NS_PER_S = 1_000_000_000
_NODE_BASE_MASK = 0x7E0
_MAX_WAIT_S = 0.05
"""Longest wait for a frame in `run`, so that `stop` is noticed promptly."""
_SERIAL_NUMBER_BASE = 0x5E000000
CONTROL_PERIOD_MAX_S = 3600.0
"""The longest control period the emulator takes: one SYNC an hour (lockstep integrates a
whole period per SYNC)."""


@dataclass(frozen=True)
class EmulatorConfig:
    """Everything a `RobotEmulator` is built from; `from_scenario` takes it from a scenario."""

    plant: PlantParams = field(default_factory=PlantParams)
    initial_pose: InitialPose = field(default_factory=InitialPose)
    disturbance: Disturbance = field(default_factory=Disturbance)
    noise: NoiseParams = field(default_factory=NoiseParams)
    seed: int = param(0, "", "seed of the encoder noise and of the random faults", ge=0)
    control_period_s: float = param(
        0.005,
        "s",
        "the host's control period: one lockstep SYNC, and the TRUE_POSE rate",
        gt=0,
        le=CONTROL_PERIOD_MAX_S,
    )
    left_node_id: int = param(1, "", "node id of the left driver", ge=NODE_ID_MIN, le=NODE_ID_MAX)
    right_node_id: int = param(2, "", "node id of the right driver", ge=NODE_ID_MIN, le=NODE_ID_MAX)
    flash_dir: Path | None = None
    """Where the drivers keep their parameter files; None: in memory only."""
    faults: Faults = field(default_factory=Faults)
    true_pose_period_s: float = param(
        1.0 / TRUE_POSE_MAX_RATE_HZ, "s", "shortest time between two TRUE_POSE frames", gt=0
    )
    boot_duration_s: float = param(
        0.0, "s", "how long a driver stays in BOOT, in real time (lockstep: none)", ge=0, le=1
    )
    motor_sign_left: int = param(
        1, "", "+1 if a positive left motor torque drives the robot forward", choices=(1, -1)
    )
    motor_sign_right: int = param(
        1, "", "+1 if a positive right motor torque drives the robot forward", choices=(1, -1)
    )
    supply_voltage_v: float = param(24.0, "V", "the drivers' supply voltage", ge=0, le=63.75)
    temperature_c: int = param(30, "degC", "the drivers' temperature", ge=-128, le=127)

    def __post_init__(self) -> None:
        check_params(self)
        if self.left_node_id == self.right_node_id:
            raise ConfigError(
                f"EmulatorConfig: left_node_id and right_node_id are both {self.left_node_id}"
            )
        for knob, node_id in self.faults.node_ids.items():
            if node_id not in (self.left_node_id, self.right_node_id):
                raise ConfigError(
                    f"faults.{knob}: node {node_id} is neither the left driver "
                    f"({self.left_node_id}) nor the right driver ({self.right_node_id})"
                )
        # The drivers' factory counts_per_rev is the encoder's: it must be a value they hold.
        counts_per_rev = PARAMETERS[ParamId.COUNTS_PER_REV]
        if not counts_per_rev.accepts(self.plant.encoder_cpr):
            raise ConfigError(
                f"plant.encoder_cpr: {self.plant.encoder_cpr} counts is outside the range of "
                f"the drivers' counts_per_rev parameter, [{counts_per_rev.minimum}, "
                f"{counts_per_rev.maximum}]"
            )

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        *,
        control_period_s: float | None = None,
        left_node_id: int = 1,
        right_node_id: int = 2,
        flash_dir: Path | None = None,
        faults: Faults | None = None,
    ) -> EmulatorConfig:
        """The emulator of `scenario`'s plant, start pose, disturbance, noise, seed, rate and
        faults. `control_period_s` replaces the scenario's period (1 / control_rate_hz), for a
        host that runs at another rate; `faults` replaces the scenario's `[faults]` table."""
        return cls(
            plant=scenario.plant,
            initial_pose=scenario.initial_pose,
            disturbance=scenario.disturbance,
            noise=scenario.noise,
            seed=scenario.seed,
            control_period_s=(
                1.0 / scenario.control_rate_hz if control_period_s is None else control_period_s
            ),
            left_node_id=left_node_id,
            right_node_id=right_node_id,
            flash_dir=flash_dir,
            faults=scenario.faults if faults is None else faults,
        )

    @property
    def true_pose_every(self) -> int:
        """TRUE_POSE goes with every k-th SYNC: k = ceil(rate / 200 Hz)."""
        return max(1, math.ceil(self.true_pose_period_s / self.control_period_s - 1e-9))

    def node_slot(self, node_id: int) -> int | None:
        """0 for the left driver's node id, 1 for the right's, None for NO_NODE."""
        if node_id == NO_NODE:
            return None
        return _LEFT if node_id == self.left_node_id else _RIGHT


@dataclass(frozen=True)
class EmulatorCounters:
    """What the emulator as a whole received, sent, ignored and injected."""

    frames_received: int = 0
    frames_sent: int = 0
    syncs: int = 0
    unknown_id: int = 0
    """Frames with an identifier outside the protocol."""
    not_for_drivers: int = 0
    """Protocol frames no driver receives (another node's, or a driver's own kind)."""
    bad_length: int = 0
    """SYNC, COMMAND and PARAM_REQUEST frames of the wrong length (TORQUE: see the drivers)."""
    bad_value: int = 0
    """COMMAND and PARAM_REQUEST frames that do not decode (unknown command, operation...)."""
    internal_errors: int = 0
    """Exceptions while handling a frame: a bug, logged with its traceback."""
    receive_errors: int = 0
    send_errors: int = 0
    rx_dropped: int = 0
    rx_corrupted: int = 0
    tx_dropped: int = 0
    tx_corrupted: int = 0
    tx_delayed: int = 0
    muted: int = 0
    """Answers a mute driver did not send."""
    heartbeats_suppressed: int = 0
    true_poses_sent: int = 0
    transport_rejected: int = 0
    """Frames the transport could not carry (extended, remote, error, FD)."""
    serial_dropped: int = 0
    """Serial packets thrown away by the serial decoder (garbage, CRC, overlong)."""


_TALLY_KEYS = tuple(
    f.name
    for f in dataclasses.fields(EmulatorCounters)
    if f.name not in ("transport_rejected", "serial_dropped")
)


class RobotEmulator:
    """Two motor drivers and the robot they move, served on `transport`.

    `lockstep` selects the clock (module docstring). The emulator does not own the transport:
    whoever opened it closes it, after `stop()`.
    """

    def __init__(self, transport: Transport, config: EmulatorConfig, *, lockstep: bool) -> None:
        self.transport = transport
        self.config = config
        self.lockstep = lockstep
        plant_params = config.plant
        self._plant = Plant(
            plant_params,
            x_m=config.initial_pose.x_m,
            y_m=config.initial_pose.y_m,
            theta_rad=config.initial_pose.theta_rad,
            disturbance=config.disturbance,
            noise=config.noise,
            rng=np.random.default_rng(config.seed),
        )
        faults = config.faults
        self._frame_faults = FrameFaults(faults, config.seed)
        self._latency_ns = round(faults.latency_s * _NS_PER_S)
        self._period_ns = round(config.control_period_s * _NS_PER_S)
        self._max_step_ns = max(1, int(plant_params.internal_step_s * _NS_PER_S))
        self._true_pose_every = config.true_pose_every
        boot_ns = 0 if lockstep else round(config.boot_duration_s * _NS_PER_S)

        def at_ns(node_id: int, t_s: float) -> tuple[int | None, int]:
            # A time the schema lets through may be past any run (1e300 s): that is never.
            t_ns = t_s * _NS_PER_S
            return config.node_slot(node_id), NEVER_NS if t_ns >= NEVER_NS else round(t_ns)

        self._stuck_slot, self._stuck_ns = at_ns(
            faults.stuck_encoder_node_id, faults.stuck_encoder_at_s
        )
        self._reset_slot, self._reset_ns = at_ns(faults.reset_node_id, faults.reset_at_s)
        if self._reset_slot is None:
            self._reset_ns = NEVER_NS
        self._silent_heartbeat_slot, self._heartbeat_stop_ns = at_ns(
            faults.heartbeat_stop_node_id, faults.heartbeat_stop_at_s
        )
        self._mute_slot = config.node_slot(faults.mute_node_id)

        self._drivers: tuple[DriverFirmware, DriverFirmware] = (
            self._make_driver(_LEFT, config.left_node_id, config.motor_sign_left, boot_ns),
            self._make_driver(_RIGHT, config.right_node_id, config.motor_sign_right, boot_ns),
        )
        self._tally: dict[str, int] = dict.fromkeys(_TALLY_KEYS, 0)
        self._outbox: deque[tuple[int, Frame]] = deque()
        self._frame_faults_on = not lockstep
        """Whether the frame faults apply yet: in lockstep from the first SYNC on."""
        self._now_ns = 0
        self._t0_ns = 0
        self._sync_count = 0
        self._powered = False
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop_event: threading.Event | None = None

    def _make_driver(
        self, slot: int, node_id: int, motor_sign: int, boot_ns: int
    ) -> DriverFirmware:
        config = self.config
        side = WheelSide.LEFT if slot == _LEFT else WheelSide.RIGHT
        hardware = DriverHardware(
            mounted_side=side,
            factory_node_id=node_id,
            motor_sign=motor_sign,
            peak_torque_nm=config.plant.torque_limit_nm,
            encoder_cpr=config.plant.encoder_cpr,
            serial_number=_SERIAL_NUMBER_BASE + slot + 1,
            supply_voltage_v=config.supply_voltage_v,
            temperature_c=config.temperature_c,
            boot_duration_ns=boot_ns,
        )
        flash: Flash
        if config.flash_dir is None:
            flash = MemoryFlash()
        else:
            flash = FileFlash(config.flash_dir / f"{side.name.lower()}-driver.json")

        def send(frame: Frame) -> None:
            self._driver_send(slot, frame)

        def wheel_counts() -> int:
            return self._noise_free_counts(slot)

        faulty = config.faults.on_frames or slot in (self._mute_slot, self._silent_heartbeat_slot)
        # A driver without faults to inject sends straight on: one call less per frame.
        return DriverFirmware(hardware, flash, send if faulty else self._transmit, wheel_counts)

    # ------------------------------------------------------------------------- service

    def service(self, timeout_s: float = 0.0) -> int:
        """Handle every frame available now, waiting up to `timeout_s` for the first.

        In real time, then advance the plant to now and send what is due. Returns the number
        of frames handled. Never raises on bad input: it is counted and ignored.
        """
        if not self._powered:
            with self._lock:
                self._power_on()
        frame = self._receive(timeout_s)
        handled = 0
        with self._lock:
            while frame is not None:
                handled += 1
                try:
                    self._handle(frame)
                except Exception:
                    self._tally["internal_errors"] += 1
                    logger.exception("afsmc-sim: internal error while handling %r", frame)
                frame = self._receive(0.0)
            if not self.lockstep:
                now_ns = time.monotonic_ns() - self._t0_ns
                self._advance_to(now_ns)
                if self._outbox:
                    self._release(now_ns)
        return handled

    def run(self, stop: threading.Event) -> None:
        """Serve until `stop` is set."""
        while not stop.is_set():
            self.service(self._wait_s())

    def start(self, cpus: Collection[int] = ()) -> None:
        """Serve in a daemon thread until `stop()`; on the CPUs `cpus` if given (the error of
        os.sched_setaffinity, and no thread left running, if those cannot be had)."""
        if self._thread is not None:
            raise RuntimeError("RobotEmulator.start: already running")
        stop = threading.Event()
        placed = threading.Event()
        refused: list[Exception] = []

        def serve() -> None:
            try:
                if cpus:
                    os.sched_setaffinity(0, cpus)  # this thread's, before it does anything
            except Exception as exc:  # OSError, or a ValueError for a negative CPU number
                refused.append(exc)
            finally:
                placed.set()
            if not refused:
                self.run(stop)

        thread = threading.Thread(target=serve, name="afsmc-sim emulator", daemon=True)
        thread.start()
        placed.wait()
        if refused:
            thread.join()
            raise refused[0]
        self._stop_event, self._thread = stop, thread

    def stop(self) -> None:
        """Stop the thread `start()` started and wait for it; nothing if none runs."""
        if self._thread is None or self._stop_event is None:
            return
        self._stop_event.set()
        self._thread.join()
        self._thread = None
        self._stop_event = None

    @property
    def thread_id(self) -> int | None:
        """The native id of the thread `start()` started (None when none runs): what
        os.sched_setaffinity and the tools of the operating system take."""
        return None if self._thread is None else self._thread.native_id

    def __enter__(self) -> RobotEmulator:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.stop()

    # ---------------------------------------------------------------------- snapshots

    @property
    def true_pose(self) -> tuple[float, float, float]:
        """The robot's true (x_m, y_m, theta_rad); theta is not wrapped."""
        with self._lock:
            return self._plant.pose

    @property
    def time_s(self) -> float:
        """Emulator time: virtual time of the last SYNC in lockstep, else time since start."""
        with self._lock:
            return self._now_ns / _NS_PER_S

    @property
    def drivers(self) -> Mapping[int, DriverStatus]:
        """Each driver's status, keyed by the node id it was started with (left, right)."""
        config = self.config
        with self._lock:
            left, right = self._drivers
            return {
                config.left_node_id: left.status(self._now_ns),
                config.right_node_id: right.status(self._now_ns),
            }

    @property
    def counters(self) -> EmulatorCounters:
        """What the emulator as a whole saw and did."""
        with self._lock:
            tally = dict(self._tally)
        dropped: Any = getattr(self.transport, "dropped", 0)
        return EmulatorCounters(
            **tally,
            transport_rejected=int(self.transport.rejected),
            serial_dropped=int(dropped),
        )

    # ----------------------------------------------------------------------- internals

    def _power_on(self) -> None:
        self._powered = True
        self._t0_ns = time.monotonic_ns()
        for driver in self._drivers:
            driver.boot(0, power_on=True)

    def _wait_s(self) -> float:
        if self.lockstep:
            return _MAX_WAIT_S
        with self._lock:
            next_ns = self._next_event_ns()
            if self._outbox:
                next_ns = min(next_ns, self._outbox[0][0])
            now_ns = time.monotonic_ns() - self._t0_ns
        return max(0.0, min(_MAX_WAIT_S, (next_ns - now_ns) / _NS_PER_S))

    def _receive(self, timeout_s: float) -> Frame | None:
        try:
            return self.transport.recv(timeout_s)
        except TransportError as exc:
            self._tally["receive_errors"] += 1
            logger.debug("afsmc-sim: receive failed: %s", exc)
            if timeout_s > 0:
                time.sleep(min(timeout_s, _MAX_WAIT_S))  # no busy loop on a dead bus
            return None

    def _handle(self, frame: Frame) -> None:
        self._tally["frames_received"] += 1
        if not self.lockstep:
            self._advance_to(self._arrival_ns())
        arbitration_id = frame.arbitration_id
        if arbitration_id == SYNC_ID:
            self._frame_faults_on = True
        seen = self._through_rx_faults(frame)
        if arbitration_id == SYNC_ID:
            self._on_sync(frame, seen)
        elif seen is not None:
            self._dispatch(seen)

    def _through_rx_faults(self, frame: Frame) -> Frame | None:
        """`frame` as the drivers receive it, or None if the injected faults lose it."""
        if not (self._frame_faults_on and self._frame_faults.active):
            return frame
        seen, flipped = self._frame_faults.apply(frame)
        if seen is None:
            self._tally["rx_dropped"] += 1
        elif flipped:
            self._tally["rx_corrupted"] += 1
        return seen

    def _dispatch(self, frame: Frame) -> None:
        """A frame other than SYNC, to the drivers it is for."""
        arbitration_id = frame.arbitration_id
        if arbitration_id == TORQUE_ID:
            left, right = self._drivers
            left.on_torque(frame, self._now_ns)
            right.on_torque(frame, self._now_ns)
        elif arbitration_id == COMMAND_ID:
            self._on_command(frame)
        elif PARAM_REQUEST_BASE < arbitration_id <= PARAM_REQUEST_BASE + NODE_ID_MAX:
            self._on_param_request(arbitration_id - PARAM_REQUEST_BASE, frame)
        elif is_protocol_id(arbitration_id):
            self._tally["not_for_drivers"] += 1
        else:
            self._tally["unknown_id"] += 1

    def _on_command(self, frame: Frame) -> None:
        command = self._decoded(Command.decode, frame)
        if command is None:
            return
        for driver in self._drivers:
            if command.addresses(driver.node_id):
                driver.on_command(command.command, self._now_ns)

    def _on_param_request(self, node_id: int, frame: Frame) -> None:
        targets = [driver for driver in self._drivers if driver.node_id == node_id]
        if not targets:
            self._tally["not_for_drivers"] += 1
            return
        request = self._decoded(ParamRequest.decode, frame)
        if request is None:
            return
        for driver in targets:
            driver.on_param_request(request, self._now_ns)

    def _decoded(self, decode: Callable[[Frame], _Message], frame: Frame) -> _Message | None:
        """`decode(frame)`, or None with the frame counted as of bad length or value."""
        try:
            return decode(frame)
        except LengthError:
            self._tally["bad_length"] += 1
        except ProtocolError:
            self._tally["bad_value"] += 1
        return None

    def _on_sync(self, frame: Frame, seen: Frame | None) -> None:
        """A SYNC: the plant (lockstep) and the truth see `frame`, the drivers `seen`."""
        if len(frame.data) != 1:
            self._tally["bad_length"] += 1
            return
        self._tally["syncs"] += 1
        index = self._sync_count
        self._sync_count = index + 1
        if self.lockstep:
            t_ns = index * self._period_ns
            self._advance_to(t_ns)
            if self._outbox:
                self._release(t_ns)
        now_ns = self._now_ns
        counts_right, counts_left, speed_right, speed_left, x_m, y_m, theta_rad = (
            self._plant.read_encoders_and_pose()
        )
        if seen is not None:
            counter = seen.data[0]
            left, right = self._drivers
            stuck = self._stuck_slot
            stuck_now = stuck is not None and now_ns >= self._stuck_ns
            left.on_sync(counter, now_ns, counts_left, speed_left, stuck_now and stuck == _LEFT)
            right.on_sync(counter, now_ns, counts_right, speed_right, stuck_now and stuck == _RIGHT)
        if index % self._true_pose_every == 0:
            self._send_true_pose(frame.data[0], x_m, y_m, theta_rad)

    def _send_true_pose(self, sync_counter: int, x_m: float, y_m: float, theta_rad: float) -> None:
        try:
            frame = TruePose(sync_counter, x_m, y_m, math.remainder(theta_rad, math.tau)).encode()
        except ProtocolError:
            return  # a pose the frame cannot carry; the run log shows the gap
        self._tally["true_poses_sent"] += 1
        self._transmit(frame)

    def _arrival_ns(self) -> int:
        """Real time: when the frame being handled arrived, in emulator time.

        A transport that knows (`rx_timestamp_s`, the bus's time stamp on the host clock) says
        when; else it is now. So a late wake-up of the emulator's thread does not make the
        frames it finds waiting late: a TORQUE that came in time feeds the watchdog in time, as
        in firmware that takes each frame in its receive interrupt.
        """
        now_ns = time.monotonic_ns() - self._t0_ns
        stamp_s: float | None = getattr(self.transport, "rx_timestamp_s", None)
        if stamp_s is None:
            return now_ns
        arrival_ns = now_ns + round((stamp_s - time.time()) * _NS_PER_S)
        return max(self._now_ns, min(now_ns, arrival_ns))

    def _next_event_ns(self) -> int:
        left, right = self._drivers
        return min(left.next_event_ns, right.next_event_ns, self._reset_ns)

    def _advance_to(self, t_end_ns: int) -> None:
        """Integrate the plant up to `t_end_ns`, handling each driver event at its time."""
        while True:
            event_ns = self._next_event_ns()
            if event_ns > t_end_ns:
                self._integrate(t_end_ns)
                return
            self._integrate(event_ns)
            now_ns = self._now_ns
            if now_ns >= self._reset_ns and self._reset_slot is not None:
                self._reset_ns = NEVER_NS
                self._drivers[self._reset_slot].boot(now_ns, power_on=False)
            for driver in self._drivers:
                if driver.next_event_ns <= now_ns:
                    driver.on_time(now_ns)

    def _integrate(self, t_end_ns: int) -> None:
        """Substeps of at most `internal_step_s` from now to `t_end_ns`, torque lag in each."""
        t0_ns = self._now_ns
        span_ns = t_end_ns - t0_ns
        if span_ns <= 0:
            return
        steps = -(-span_ns // self._max_step_ns)
        h_s = span_ns / steps / _NS_PER_S
        left, right = self._drivers
        ahead_left = left.current_steps(h_s, steps)
        ahead_right = None if ahead_left is None else right.current_steps(h_s, steps)
        if ahead_left is not None and ahead_right is not None:  # no overcurrent trip ahead
            (lefts, applied_left), (rights, applied_right) = ahead_left, ahead_right
            left.settle_current(applied_left)
            right.settle_current(applied_right)
            self._now_ns = t_end_ns
            self._plant.step_each(h_s, rights, lefts)
            return
        plant_step = self._plant.step
        for i in range(1, steps + 1):
            t_ns = t0_ns + span_ns * i // steps
            self._now_ns = t_ns
            tau_left_nm = left.current_step(h_s, t_ns)
            tau_right_nm = right.current_step(h_s, t_ns)
            plant_step(h_s, tau_right_nm, tau_left_nm)

    def _noise_free_counts(self, slot: int) -> int:
        """The encoder reading of a wheel now, without noise (where a reboot restarts from)."""
        p = self.config.plant
        right_rad, left_rad = self._plant.wheel_angles_rad
        if slot == _LEFT:
            return encoder_counts(
                left_rad, p.encoder_cpr, p.encoder_sign_left, p.encoder_start_counts
            )
        return encoder_counts(
            right_rad, p.encoder_cpr, p.encoder_sign_right, p.encoder_start_counts
        )

    def _driver_send(self, slot: int, frame: Frame) -> None:
        """A frame a driver puts on the bus, through the injected faults."""
        base = frame.arbitration_id & _NODE_BASE_MASK
        if slot == self._mute_slot and base in (ENCODER_BASE, PARAM_RESPONSE_BASE):
            self._tally["muted"] += 1
            return
        if (
            slot == self._silent_heartbeat_slot
            and base == HEARTBEAT_BASE
            and self._now_ns >= self._heartbeat_stop_ns
        ):
            self._tally["heartbeats_suppressed"] += 1
            return
        if not self._frame_faults_on:
            self._transmit(frame)
            return
        if self._frame_faults.active:
            faulted, flipped = self._frame_faults.apply(frame)
            if faulted is None:
                self._tally["tx_dropped"] += 1
                return
            if flipped:
                self._tally["tx_corrupted"] += 1
            frame = faulted
        if self._latency_ns:
            self._tally["tx_delayed"] += 1
            self._outbox.append((self._now_ns + self._latency_ns, frame))
            return
        self._transmit(frame)

    def _release(self, t_ns: int) -> None:
        """Send the delayed frames due by `t_ns`, in the order they were sent."""
        outbox = self._outbox
        while outbox and outbox[0][0] <= t_ns:
            self._transmit(outbox.popleft()[1])

    def _transmit(self, frame: Frame) -> None:
        try:
            self.transport.send(frame)
        except TransportError as exc:
            self._tally["send_errors"] += 1
            logger.debug("afsmc-sim: send failed: %s", exc)
        else:
            self._tally["frames_sent"] += 1

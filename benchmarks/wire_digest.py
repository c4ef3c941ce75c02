"""What the daemon puts on the wire and what it measures, as digests to compare across changes.

    .venv/bin/python benchmarks/wire_digest.py

For every shipped scenario and controller, one lockstep run through the emulator (deterministic:
the same inputs give the same frames): the SHA-256 of every frame either side sent, in the
order the daemon saw them (direction, identifier, data), the frame count, and the SHA-256 of
the run's tracking metrics (their float values, exactly). A refactoring that keeps the wire and
the control unchanged prints the same lines before and after.
"""

from __future__ import annotations

import hashlib
import struct

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.config.scenario import shipped_scenarios
from afsmc_hil.core.controllers import CONTROLLERS
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.transport import Transport
from firmware_protocol import Frame


class _Recorded:
    """The daemon's transport, with every frame sent and received hashed in order."""

    def __init__(self, inner: Transport) -> None:
        self.inner = inner
        self.digest = hashlib.sha256()
        self.frames = 0

    @property
    def rejected(self) -> int:
        return self.inner.rejected

    def _add(self, sent: bool, frame: Frame) -> None:
        self.digest.update(struct.pack("<?HB", sent, frame.arbitration_id, len(frame.data)))
        self.digest.update(frame.data)
        self.frames += 1

    def send(self, frame: Frame) -> None:
        self._add(True, frame)
        self.inner.send(frame)

    def recv(self, timeout_s: float | None) -> Frame | None:
        frame = self.inner.recv(timeout_s)
        if frame is not None:
            self._add(False, frame)
        return frame

    def close(self) -> None:
        self.inner.close()


def digest_of_run(scenario: str, controller: str) -> tuple[str, int, str]:
    recorders: list[_Recorded] = []

    def record(inner: Transport) -> _Recorded:
        recorders.append(_Recorded(inner))
        return recorders[0]

    config = config_for_scenario(
        scenario, bus={"interface": "virtual"}, controller={"type": controller}
    )
    run = run_on_emulator(config, wrap_transport=record)
    metrics = hashlib.sha256()
    if run.metrics is not None:
        for name, value in sorted(run.metrics.as_dict().items()):
            metrics.update(name.encode())
            metrics.update(struct.pack("<d", float("nan") if value is None else value))
    wire = recorders[0]
    return wire.digest.hexdigest(), wire.frames, metrics.hexdigest()


def main() -> None:
    print("scenario controller frames wire-sha256 metrics-sha256 (first 16 hex digits)")
    for scenario in shipped_scenarios():
        for controller in sorted(CONTROLLERS):
            wire, frames, metrics = digest_of_run(scenario, controller)
            print(f"{scenario} {controller} {frames} {wire[:16]} {metrics[:16]}")


if __name__ == "__main__":
    main()

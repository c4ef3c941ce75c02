"""Receiver-side E2E check of one stream of protected frames, counting each kind of rejection.

One checker per sender and message: the daemon keeps one per driver for ENCODER, each driver
(and the emulator's) one for TORQUE. A frame is accepted when its identifier and length are
right, its CRC matches and its counter advanced by 1..``max_delta`` (mod 16) since the last
accepted frame; the first frame after construction or ``reset()`` only needs a good CRC.

A counter that did not advance (delta 0) is ``repeated``; one that went back or jumped further
than ``max_delta`` is ``out_of_sequence``, rejected, and becomes the new reference so that the
stream resynchronises on the next frame. When the caller knows the counter this cycle must carry
(the low 4 bits of the SYNC counter) it passes it: any other counter is then ``unexpected``, and
a matching one only has to differ from the last accepted counter, however many cycles passed.
Pure computation, no I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

from .errors import CounterError, CrcError, LengthError, UnknownIdError
from .frame import Frame
from .ids import TORQUE_ID, encoder_id
from .messages import Encoder, Torque

DEFAULT_MAX_DELTA = 3
"""Up to two frames may be lost between two accepted ones."""


class _Protected(Protocol):
    @property
    def counter(self) -> int: ...


M = TypeVar("M", bound=_Protected)


@dataclass(frozen=True, slots=True)
class E2ECounts:
    """What a checker saw. ``lost`` counts frames missing between accepted ones (not rejections)."""

    accepted: int = 0
    lost: int = 0
    wrong_id: int = 0
    length: int = 0
    crc: int = 0
    repeated: int = 0
    out_of_sequence: int = 0
    unexpected: int = 0

    @property
    def rejected(self) -> int:
        """All rejected frames."""
        return (
            self.wrong_id
            + self.length
            + self.crc
            + self.repeated
            + self.out_of_sequence
            + self.unexpected
        )


class E2EChecker(Generic[M]):
    """Accepts or rejects the frames of one protected stream and counts why.

    ``accept(frame)`` returns the decoded message or raises the ProtocolError that rejected it
    (UnknownIdError, LengthError, CrcError, CounterError, RangeError), after counting it.
    """

    def __init__(
        self,
        message: str,
        arbitration_id: int,
        decode: Callable[[Frame], M],
        *,
        max_delta: int = DEFAULT_MAX_DELTA,
    ) -> None:
        if not 1 <= max_delta <= 7:
            raise ValueError(f"max_delta {max_delta} is outside [1, 7]")
        self.message = message
        self.arbitration_id = arbitration_id
        self.max_delta = max_delta
        self._decode = decode
        self._last: int | None = None
        self._counts: dict[str, int] = dict.fromkeys(E2ECounts.__slots__, 0)

    @property
    def last_counter(self) -> int | None:
        """The counter of the last accepted frame; None before the first one."""
        return self._last

    @property
    def counts(self) -> E2ECounts:
        """A snapshot of the counts."""
        return E2ECounts(**self._counts)

    def reset(self) -> None:
        """Forget the last counter (the sender restarted); the counts are kept."""
        self._last = None

    def accept(self, frame: Frame, expected_counter: int | None = None) -> M:
        """The message in ``frame`` if the stream accepts it; else the counted rejection, raised."""
        counts = self._counts
        if frame.arbitration_id != self.arbitration_id:
            counts["wrong_id"] += 1
            raise UnknownIdError(frame.arbitration_id, self.message)
        try:
            message = self._decode(frame)
        except LengthError:
            counts["length"] += 1
            raise
        except CrcError:
            counts["crc"] += 1
            raise
        counter = message.counter
        last = self._last
        if expected_counter is not None and counter != expected_counter & 0x0F:
            counts["unexpected"] += 1
            raise CounterError(self.message, "unexpected", counter, expected_counter & 0x0F)
        if last is not None:
            delta = (counter - last) & 0x0F
            if delta == 0:
                counts["repeated"] += 1
                raise CounterError(self.message, "repeated", counter, last)
            if delta > self.max_delta and expected_counter is None:
                counts["out_of_sequence"] += 1
                self._last = counter
                raise CounterError(self.message, "out_of_sequence", counter, last)
            counts["lost"] += delta - 1
        self._last = counter
        counts["accepted"] += 1
        return message


def torque_checker(*, max_delta: int = DEFAULT_MAX_DELTA) -> E2EChecker[Torque]:
    """The checker a driver runs on TORQUE frames; only accepted ones feed its watchdog.

    Pass the last SYNC counter received as ``expected_counter`` to ``accept``.
    """
    return E2EChecker("TORQUE", TORQUE_ID, Torque.decode, max_delta=max_delta)


def encoder_checker(node_id: int, *, max_delta: int = DEFAULT_MAX_DELTA) -> E2EChecker[Encoder]:
    """The checker the host runs on the ENCODER frames of ``node_id``.

    Pass the counter of the SYNC just sent as ``expected_counter`` to ``accept``.
    """
    return E2EChecker("ENCODER", encoder_id(node_id), Encoder.decode, max_delta=max_delta)

"""Bus captures with can-utils' candump: start `candump -L` into a file, stop it, parse the log.

The capture runs as its own process, as it would beside a daemon under test, so it sees the bus
as any other peer does. Parsing is pure (`parse_candump_log`: text in, frames out); the capture
process and the file are the thin shell around it.
"""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO

CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x7FF
CLASSIC_MAX_LEN = 8
FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
# Where the kernel lists the CAN receivers; a new raw entry on the channel is candump's socket.
RCVLIST_ALL = Path("/proc/net/can/rcvlist_all")
POLL_PERIOD_S = 0.02

_LINE = re.compile(
    r"\((?P<timestamp>\d+\.\d+)\) (?P<channel>\S+) "
    r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})(?P<separator>##?)(?P<payload>\S*)"
)
_HEX = re.compile(r"(?:[0-9A-Fa-f]{2})*")


class CaptureError(Exception):
    """candump could not start, stopped on its own, or would not stop."""


class CandumpParseError(ValueError):
    """A line of a candump log is not `(timestamp) channel ID#DATA` (or ID#R, ID##FDATA)."""


@dataclass(frozen=True)
class CandumpFrame:
    """One frame of a `candump -L` log. `dlc` is the data length, or the requested one for RTR."""

    timestamp_s: float
    channel: str
    can_id: int
    data: bytes
    dlc: int
    is_extended_id: bool
    is_remote_frame: bool = False
    is_error_frame: bool = False
    fd_flags: int | None = None

    @property
    def is_fd(self) -> bool:
        return self.fd_flags is not None


def parse_candump_line(line: str) -> CandumpFrame:
    """Parses one line of `candump -L`; raises CandumpParseError saying what is wrong."""
    match = _LINE.fullmatch(line.strip())
    if match is None:
        raise CandumpParseError("not '(timestamp) channel ID#DATA'")
    id_text = match["id"]
    can_id = int(id_text, 16)
    is_extended_id = len(id_text) == 8
    is_error_frame = is_extended_id and bool(can_id & CAN_ERR_FLAG)
    if is_error_frame:
        can_id &= CAN_EFF_MASK
    elif is_extended_id and can_id > CAN_EFF_MASK:
        raise CandumpParseError(f"extended ID {id_text} is over 29 bits")
    elif not is_extended_id and can_id > CAN_SFF_MASK:
        raise CandumpParseError(f"standard ID {id_text} is over 11 bits")
    data, dlc, is_remote_frame, fd_flags = _parse_payload(match["separator"], match["payload"])
    return CandumpFrame(
        timestamp_s=float(match["timestamp"]),
        channel=match["channel"],
        can_id=can_id,
        data=data,
        dlc=dlc,
        is_extended_id=is_extended_id,
        is_remote_frame=is_remote_frame,
        is_error_frame=is_error_frame,
        fd_flags=fd_flags,
    )


def _parse_payload(separator: str, payload: str) -> tuple[bytes, int, bool, int | None]:
    """(data, dlc, is_remote_frame, fd_flags) from what follows the ID."""
    if separator == "##":
        if not payload or not _HEX.fullmatch(payload[1:]):
            raise CandumpParseError("CAN FD payload is not a flags digit and hex bytes")
        data = bytes.fromhex(payload[1:])
        if len(data) not in FD_LENGTHS:
            raise CandumpParseError(f"{len(data)} bytes is no CAN FD length")
        return data, len(data), False, int(payload[0], 16)
    if payload[:1] in ("R", "r"):
        dlc_text = payload[1:]
        if dlc_text and not re.fullmatch(r"[0-8]", dlc_text):
            raise CandumpParseError(f"remote frame DLC {dlc_text!r} is not 0 to 8")
        return b"", int(dlc_text) if dlc_text else 0, True, None
    if not _HEX.fullmatch(payload):
        raise CandumpParseError("data is not whole hex bytes")
    data = bytes.fromhex(payload)
    if len(data) > CLASSIC_MAX_LEN:
        raise CandumpParseError(f"{len(data)} data bytes in a classic CAN frame")
    return data, len(data), False, None


def parse_candump_log(text: str, source: str = "candump log") -> list[CandumpFrame]:
    """Parses every non-empty line of a `candump -L` log; errors name the source and line."""
    frames = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            frames.append(parse_candump_line(line))
        except CandumpParseError as error:
            raise CandumpParseError(f"{source}:{number}: {error}: {line!r}") from None
    return frames


def read_candump_log(path: Path) -> list[CandumpFrame]:
    return parse_candump_log(path.read_text(), source=str(path))


def raw_receivers(channel: str, rcvlist: str) -> int:
    """Counts the raw sockets receiving on `channel` in the text of /proc/net/can/rcvlist_all."""
    count = 0
    for line in rcvlist.splitlines():
        fields = line.split()
        if len(fields) >= 2 and fields[0] == channel and fields[-1] == "raw":
            count += 1
    return count


class CandumpCapture:
    """A running `candump -L CHANNEL` writing to `path`; use `candump_capture` to start one."""

    def __init__(self, path: Path, channel: str, ready_timeout_s: float) -> None:
        self.path = path
        self.channel = channel
        self.stderr_path = path.with_name(path.name + ".stderr")
        candump = shutil.which("candump")
        if candump is None:
            raise CaptureError("candump is not on PATH: install can-utils")
        # Line-buffered, so the log can be read while the capture runs.
        stdbuf = shutil.which("stdbuf")
        command = [*([stdbuf, "-oL"] if stdbuf else []), candump, "-L", channel]
        receivers_before = self._raw_receivers()
        self._stdout: IO[bytes] = path.open("wb")
        self._stderr: IO[bytes] = self.stderr_path.open("wb")
        self._process = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=self._stdout, stderr=self._stderr
        )
        self._stopped = False
        try:
            self._wait_until_listening(receivers_before, ready_timeout_s)
        except BaseException:
            self._process.kill()
            self._process.wait()
            self._close_files()
            raise

    def _raw_receivers(self) -> int:
        try:
            return raw_receivers(self.channel, RCVLIST_ALL.read_text())
        except FileNotFoundError:  # The CAN core is not loaded yet: nobody listens.
            return 0

    def _wait_until_listening(self, receivers_before: int, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while self._raw_receivers() <= receivers_before:
            if self._process.poll() is not None:
                raise CaptureError(
                    f"candump -L {self.channel} exited with {self._process.returncode} "
                    f"before listening: {self._stderr_text()}"
                )
            if time.monotonic() > deadline:
                raise CaptureError(
                    f"candump -L {self.channel} did not open its socket within {timeout_s:g} s "
                    f"(no new raw receiver in {RCVLIST_ALL})"
                )
            time.sleep(POLL_PERIOD_S)

    def frames(self) -> list[CandumpFrame]:
        """The frames logged so far (whole lines only)."""
        text = self.path.read_text()
        complete = text[: text.rfind("\n") + 1]
        return parse_candump_log(complete, source=str(self.path))

    def wait_for_frames(self, count: int, timeout_s: float) -> list[CandumpFrame]:
        """Waits until the log holds at least `count` frames; raises CaptureError past the limit."""
        deadline = time.monotonic() + timeout_s
        while len(frames := self.frames()) < count:
            if time.monotonic() > deadline:
                raise CaptureError(
                    f"{self.path} has {len(frames)} frames after {timeout_s:g} s, expected {count}"
                )
            if self._process.poll() is not None:
                raise CaptureError(
                    f"candump -L {self.channel} exited with {self._process.returncode} "
                    f"after {len(frames)} frames: {self._stderr_text()}"
                )
            time.sleep(POLL_PERIOD_S)
        return frames

    def stop(self, timeout_s: float = 10.0) -> list[CandumpFrame]:
        """Stops candump (SIGINT, as at a terminal) and returns every frame it logged."""
        if not self._stopped:
            self._stopped = True
            exited_early = self._process.poll() is not None
            if not exited_early:
                self._process.send_signal(signal.SIGINT)
                try:
                    self._process.wait(timeout=timeout_s)
                except subprocess.TimeoutExpired:
                    self._process.kill()
                    self._process.wait()
                    self._close_files()
                    raise CaptureError(
                        f"candump -L {self.channel} did not stop within {timeout_s:g} s of "
                        "SIGINT and was killed"
                    ) from None
            self._close_files()
            if self._process.returncode != 0 or exited_early:
                raise CaptureError(
                    f"candump -L {self.channel} exited on its own with "
                    f"{self._process.returncode}: {self._stderr_text()}"
                )
        return read_candump_log(self.path)

    def _close_files(self) -> None:
        self._stdout.close()
        self._stderr.close()

    def _stderr_text(self) -> str:
        text = self.stderr_path.read_text(errors="replace").strip()
        return text or "(nothing on stderr)"


@contextmanager
def candump_capture(
    path: Path, channel: str = "vcan0", ready_timeout_s: float = 10.0
) -> Iterator[CandumpCapture]:
    """Captures `channel` into `path` with `candump -L` while the block runs.

    The capture is listening when the block starts: frames sent from then on are logged. It is
    stopped when the block ends, also on an error; call `stop()` inside the block to get the
    frames. Frames sent just before stopping may be missed: `wait_for_frames` first.
    """
    capture = CandumpCapture(path, channel, ready_timeout_s)
    try:
        yield capture
    finally:
        capture.stop()

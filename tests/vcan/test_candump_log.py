"""The candump -L log parser, on lines as can-utils writes them (runs anywhere, no bus)."""

from __future__ import annotations

import pytest

from tests.helpers.candump import CandumpFrame, CandumpParseError, parse_candump_log, raw_receivers

LOG = """\
(1797218328.140628) vcan0 123#DEADBEEF
(1797218328.222566) vcan0 12345678#
(1797218328.287825) vcan0 321#R2
(1797218328.300000) vcan0 7FF#R
(1797218328.364694) vcan0 123##5AABB
(1797218328.400001) vcan1 20000004#0000080000000000
"""


def test_parses_classic_remote_fd_and_error_frames() -> None:
    assert parse_candump_log(LOG) == [
        CandumpFrame(1797218328.140628, "vcan0", 0x123, b"\xde\xad\xbe\xef", 4, False),
        CandumpFrame(1797218328.222566, "vcan0", 0x12345678, b"", 0, True),
        CandumpFrame(1797218328.287825, "vcan0", 0x321, b"", 2, False, is_remote_frame=True),
        CandumpFrame(1797218328.3, "vcan0", 0x7FF, b"", 0, False, is_remote_frame=True),
        CandumpFrame(1797218328.364694, "vcan0", 0x123, b"\xaa\xbb", 2, False, fd_flags=5),
        CandumpFrame(
            1797218328.400001,
            "vcan1",
            0x4,
            bytes.fromhex("0000080000000000"),
            8,
            True,
            is_error_frame=True,
        ),
    ]


def test_blank_lines_are_skipped() -> None:
    assert parse_candump_log("\n(1.000000) vcan0 001#01\n\n") == [
        CandumpFrame(1.0, "vcan0", 0x001, b"\x01", 1, False)
    ]


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("vcan0 123#00", "not '(timestamp) channel ID#DATA'"),
        ("(1.000000) vcan0 12#00", "not '(timestamp) channel ID#DATA'"),
        ("(1.000000) vcan0 800#00", "standard ID 800 is over 11 bits"),
        ("(1.000000) vcan0 123#0", "data is not whole hex bytes"),
        ("(1.000000) vcan0 123#000102030405060708", "9 data bytes in a classic CAN frame"),
        ("(1.000000) vcan0 123#R9", "remote frame DLC '9' is not 0 to 8"),
        ("(1.000000) vcan0 123##0" + "00" * 9, "9 bytes is no CAN FD length"),
    ],
)
def test_a_bad_line_is_named_with_its_number(line: str, reason: str) -> None:
    with pytest.raises(CandumpParseError) as error:
        parse_candump_log(f"(1.000000) vcan0 001#01\n{line}\n", source="capture.log")
    assert str(error.value) == f"capture.log:2: {reason}: {line!r}"


def test_raw_receivers_counts_the_raw_sockets_on_one_channel() -> None:
    rcvlist = """
receive list 'rx_all':
  (any: no entry)
  device   can_id   can_mask      function          userdata       matches  ident
   vcan0     000    00000000  00000000e3590d08  0000000050bda652         0  raw
   vcan0     000    00000000  00000000e3590d08  0000000050bda653         3  raw
   vcan1     000    00000000  00000000e3590d08  0000000050bda654         0  raw
   vcan0     000    00000000  00000000e3590d08  0000000050bda655         0  bcm
"""
    assert raw_receivers("vcan0", rcvlist) == 2
    assert raw_receivers("vcan2", rcvlist) == 0

"""AUTOSAR E2E Profile 2 as used on ENCODER and TORQUE: the CRC-8 and the data-id list.

Layout of a protected frame: byte 0 is the CRC, the low nibble of byte 1 the 4-bit counter. The
CRC is CRC-8/AUTOSAR (Profile 2's "8H2F": polynomial 0x2F, initial value 0xFF, final XOR 0xFF, no
reflection) over data bytes 1..n-1 followed by one data-id byte. The data id is taken from a
16-entry list indexed by the counter; here the list of a message is derived from its arbitration
id: ``data_id = (arbitration_id + 16 * counter) mod 256``.

Besides the reference byte-wise CRC this module builds lookup tables of each byte's contribution:
the CRC is affine in its input, so for a fixed layout it is the XOR of one table entry per field,
which is how the codec stays fast in CPython. Pure computation, no I/O.
"""

from __future__ import annotations

CRC8_POLYNOMIAL = 0x2F
CRC8_INITIAL = 0xFF
CRC8_FINAL_XOR = 0xFF
COUNTER_MODULUS = 16


def _byte_table() -> bytes:
    table = bytearray(256)
    for value in range(256):
        crc = value
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8_POLYNOMIAL) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[value] = crc
    return bytes(table)


_TABLE = _byte_table()


def crc8(data: bytes, initial: int = CRC8_INITIAL) -> int:
    """CRC-8/AUTOSAR of ``data`` (check value of b"123456789" is 0xDF)."""
    crc = initial
    table = _TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ CRC8_FINAL_XOR


def data_id(arbitration_id: int, counter: int) -> int:
    """The Profile 2 data id of a message at a counter value: ``(id + 16 * counter) mod 256``."""
    return (arbitration_id + COUNTER_MODULUS * counter) & 0xFF


def data_id_list(arbitration_id: int) -> tuple[int, ...]:
    """The 16-entry Profile 2 DataIDList of the message with ``arbitration_id``."""
    return tuple(data_id(arbitration_id, counter) for counter in range(COUNTER_MODULUS))


def profile2_crc(arbitration_id: int, data: bytes) -> int:
    """The CRC a Profile 2 protected frame must carry in byte 0 (counter read from byte 1)."""
    return crc8(bytes(data[1:]) + bytes((data_id(arbitration_id, data[1] & 0x0F),)))


def protect(arbitration_id: int, data: bytes) -> bytes:
    """``data`` with byte 0 replaced by its Profile 2 CRC; the counter must already be in byte 1."""
    return bytes((profile2_crc(arbitration_id, data),)) + bytes(data[1:])


# Fast-path tables. For a CRC input of ``length`` bytes (data bytes 1..n-1 then the data id),
# crc(input) = const(length) ^ L[0][input[0]] ^ ... ^ L[length-1][input[length-1]], with L[i] the
# CRC, initial value and final XOR zero, of a message holding one byte at position i.


def _linear_crc(message: bytes) -> int:
    crc = 0
    table = _TABLE
    for byte in message:
        crc = table[crc ^ byte]
    return crc


def byte_table(length: int, position: int) -> bytes:
    """Linear contribution of the byte at ``position`` of a ``length``-byte CRC input."""
    zeros_after = bytes(length - position - 1)
    return bytes(_linear_crc(bytes((value,)) + zeros_after) for value in range(256))


def _xor_tables() -> list[bytes]:
    """``tables[k]`` maps every byte b to b ^ k (a bytes.translate table)."""
    tables = [bytes(range(256))]
    for bit in range(8):
        flip = bytes(value ^ (1 << bit) for value in range(256))
        tables += [table.translate(flip) for table in tables]
    return tables


_XOR = _xor_tables()


def pair_table(length: int, position: int) -> bytes:
    """Linear contribution of a little-endian uint16 at ``position``, ``position + 1``.

    Indexed by the uint16 value; 65536 entries.
    """
    low = byte_table(length, position)
    high = byte_table(length, position + 1)
    return b"".join(low.translate(_XOR[high[value]]) for value in range(256))


def data_id_table(length: int) -> bytes:
    """Full CRC (constant part included) of a ``length``-byte input of zeros ending in the data id.

    Indexed by the data id; XOR the linear contributions of the other bytes to get the CRC.
    """
    zeros = bytes(length - 1)
    return bytes(crc8(zeros + bytes((value,))) for value in range(256))


def head_table(arbitration_id: int, length: int) -> bytes:
    """Constant part, data id and byte-1 contribution of a frame, indexed by its byte 1.

    ``length`` is the frame's data length; byte 1 holds the counter in its low nibble.
    """
    ids = data_id_table(length)
    byte1 = byte_table(length, 0)
    return bytes(ids[data_id(arbitration_id, value & 0x0F)] ^ byte1[value] for value in range(256))

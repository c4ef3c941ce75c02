#!/usr/bin/env python3
"""Writes the uncompressed ELF kernel held inside a compressed x86 bzImage.

QEMU boots such an ELF directly through its PVH entry point, which skips decompressing the
kernel in the emulated guest: about six seconds of every boot here. Like the kernel's
scripts/extract-vmlinux, it tries each compressed stream it finds until one gives an ELF.

Usage: vcan/extract_vmlinux.py BZIMAGE OUTPUT
Exit status: 0 written, 2 no stream it can decompress gives an ELF (OUTPUT is not written).
"""

from __future__ import annotations

import lzma
import sys
import zlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

ELF_MAGIC = b"\x7fELF"
XZ_MAGIC = b"\xfd7zXZ\x00"
GZIP_MAGIC = b"\x1f\x8b\x08"


def _xz(data: bytes) -> bytes:
    return lzma.LZMADecompressor(format=lzma.FORMAT_XZ).decompress(data)


def _gzip(data: bytes) -> bytes:
    return zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(data)


DECOMPRESSORS: dict[bytes, Callable[[bytes], bytes]] = {XZ_MAGIC: _xz, GZIP_MAGIC: _gzip}


def _offsets(data: bytes, magic: bytes) -> Iterator[int]:
    offset = data.find(magic)
    while offset >= 0:
        yield offset
        offset = data.find(magic, offset + 1)


def extract_vmlinux(bzimage: bytes) -> bytes | None:
    """The ELF kernel inside `bzimage`, or None if no stream here decompresses to one."""
    for magic, decompress in DECOMPRESSORS.items():
        for offset in _offsets(bzimage, magic):
            try:
                kernel = decompress(bzimage[offset:])
            except (lzma.LZMAError, zlib.error):
                continue
            if kernel.startswith(ELF_MAGIC):
                return kernel
    return None


def main(argv: Sequence[str]) -> int:
    if len(argv) != 2:
        print("usage: extract_vmlinux.py BZIMAGE OUTPUT", file=sys.stderr)
        return 1
    source, output = Path(argv[0]), Path(argv[1])
    kernel = extract_vmlinux(source.read_bytes())
    if kernel is None:
        print(f"extract_vmlinux: no xz or gzip stream in {source} holds an ELF", file=sys.stderr)
        return 2
    partial = output.with_name(output.name + ".partial")
    partial.write_bytes(kernel)
    partial.replace(output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

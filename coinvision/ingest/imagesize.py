"""Frame size from an image file's header, read before decoding (decompression bombs).

A 1 kB PNG can claim 100000×100000 px: decoding it would allocate 10 GB. The readers call
:func:`check_image_header` before decoding a frame: it reads only the header (PNG IHDR, JPEG
SOF, TIFF first IFD, BMP info header) and refuses a frame whose claimed size is above the
frame-size limit (``max_pixels``; default :data:`MAX_FRAME_PIXELS`), far above any camera's.
Such a frame is an *unreadable frame* like a corrupt one: one warning naming the file, and
the sequence goes on. Pure standard library.
"""

from __future__ import annotations

import struct
from typing import BinaryIO

#: Default frame-size limit, px (2**28 = 268 million px, 16384×16384; a 4K camera has 8.8 M).
MAX_FRAME_PIXELS = 1 << 28

_JPEG_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7,
                       0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_JPEG_SCAN_LIMIT = 1 << 20  # bytes searched for the SOF segment


def header_size(path: str) -> tuple[int, int] | None:
    """(width, height) in px as the image file's header states it; None if the format is not
    one of PNG, JPEG, TIFF, BMP or its header cannot be parsed (the decoder then decides).

    Raises
    ------
    OSError
        The file cannot be opened or read.
    """
    with open(path, "rb") as fh:
        head = fh.read(32)
        if head.startswith(b"\x89PNG\r\n\x1a\n") and head[12:16] == b"IHDR":
            w, h = struct.unpack(">II", head[16:24])
            return int(w), int(h)
        if head.startswith(b"\xff\xd8"):
            return _jpeg_size(fh)
        if head[:4] in (b"II*\x00", b"MM\x00*"):
            return _tiff_size(fh, "<" if head[:2] == b"II" else ">")
        if head.startswith(b"BM") and len(head) >= 26:
            w, h = struct.unpack("<ii", head[18:26])
            return abs(int(w)), abs(int(h))
    return None


def check_image_header(path: str, *, max_pixels: int = MAX_FRAME_PIXELS) -> str | None:
    """None if the header's frame size is acceptable (or unknown); else why the frame is
    refused, as one line (e.g. ``"header claims 100000x100000 px (1e+10 px), above the
    frame-size limit of 268435456 px"``). An unreadable file gives None: the decoder then
    reports it with its own reason."""
    try:
        size = header_size(path)
    except (OSError, struct.error):
        return None
    if size is None:
        return None
    w, h = size
    if w <= 0 or h <= 0:
        return f"header claims {w}x{h} px (an empty image)"
    if w * h > max_pixels:
        return (f"header claims {w}x{h} px ({w * h:.3g} px), above the frame-size limit of "
                f"{max_pixels} px (not decoded)")
    return None


def _jpeg_size(fh: BinaryIO) -> tuple[int, int] | None:
    fh.seek(2)
    while fh.tell() < _JPEG_SCAN_LIMIT:
        b = fh.read(1)
        while b == b"\xff":  # fill bytes
            b = fh.read(1)
        if not b:
            return None
        marker = b[0]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            continue  # markers without a length
        raw = fh.read(2)
        if len(raw) < 2:
            return None
        (length,) = struct.unpack(">H", raw)
        if marker in _JPEG_SOF:
            data = fh.read(5)
            if len(data) < 5:
                return None
            h, w = struct.unpack(">HH", data[1:5])
            return int(w), int(h)
        if marker == 0xDA or length < 2:  # start of scan before any SOF: give up
            return None
        fh.seek(length - 2, 1)
    return None


def _tiff_size(fh: BinaryIO, order: str) -> tuple[int, int] | None:
    fh.seek(4)
    (ifd,) = struct.unpack(order + "I", fh.read(4))
    fh.seek(ifd)
    raw = fh.read(2)
    if len(raw) < 2:
        return None
    (n,) = struct.unpack(order + "H", raw)
    entries = fh.read(12 * min(n, 4096))
    found: dict[int, int] = {}
    for k in range(len(entries) // 12):
        tag, typ, _count = struct.unpack(order + "HHI", entries[12 * k:12 * k + 8])
        if tag in (256, 257):
            if typ == 3:
                (value,) = struct.unpack(order + "H", entries[12 * k + 8:12 * k + 10])
            elif typ == 4:
                (value,) = struct.unpack(order + "I", entries[12 * k + 8:12 * k + 12])
            else:
                return None
            found[tag] = int(value)
    if 256 in found and 257 in found:
        return found[256], found[257]
    return None

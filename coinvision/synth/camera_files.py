"""Test writers: rendered footage as a camera's own file (Phantom ``.cine``, Photron ``.mraw``).

So that the camera-file readers (:mod:`coinvision.ingest.readers`) are tested on round trips
with known truth: the same samples written as a 16-bit TIFF folder, a ``.cine`` and a
``.mraw`` must give the same frames, hence the same ψ. The layouts are those the readers
document (docs/file-formats.md); the files carry what a camera writes and nothing more:

- ``.cine``: grey, uncompressed, 12-bit packed (``biCompression`` 1024, rows top-down) or 16-bit
  words (rows bottom-up, as a BMP), ``RealBPP``, the frame rate, a per-frame time block (frame
  k at k / fps, to the format's 2**-32 s) and an exposure block;
- ``.mraw`` + ``.cihx``: 12-bit packed or 16-bit little-endian words (effective bits on the
  ``Lower`` side), the record rate, ``skipFrame`` 1.

Files are built in memory and written atomically (coinvision.ioutil): a test writer for small
renders, not a recorder.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coinvision.ingest.readers.packing import pack10, pack12
from coinvision.ioutil import atomic_write_bytes, atomic_write_text

#: CINE setup size written (bytes; the full SETUP structure of current files, 7240, fits).
_SETUP_LENGTH = 8192


def to_bits(frame: np.ndarray, bits: int = 12) -> np.ndarray:
    """A rendered frame (``uint8``, or ``uint16`` on the full 16-bit range) on a ``bits``-bit
    scale: round(v · (2**bits − 1) / max of its type), as ``uint16``."""
    top = 255.0 if frame.dtype == np.uint8 else 65535.0
    scaled = np.rint(frame.astype(np.float64) * (((1 << bits) - 1) / top))
    return scaled.astype(np.uint16)


def _samples(frames: Sequence[np.ndarray], bits: int) -> list[np.ndarray]:
    out = [np.asarray(f) for f in frames]
    if not out:
        raise ValueError("no frames to write")
    shape = out[0].shape
    for f in out:
        if f.ndim != 2 or f.shape != shape:
            raise ValueError("frames must be 2-D and all the same size")
        if f.size and int(f.max()) >= (1 << bits):
            raise ValueError(f"samples above {bits} bits (max {int(f.max())})")
    return out


def write_cine(path: str | os.PathLike[str], frames: Sequence[np.ndarray], fps: float, *,
               bits: int = 12, packing: str = "packed12", exposure_s: float | None = None,
               timestamps: Sequence[float] | None = None) -> Path:
    """Write ``frames`` (``bits``-bit samples, ``uint16``) as a Phantom ``.cine``.

    Parameters
    ----------
    path : path
        The file to write.
    frames : sequence of numpy.ndarray
        2-D sample arrays, rows top-down, values < 2**bits.
    fps : float
        The header's frame rate (1/s); also the time block's rate unless ``timestamps``.
    bits : int
        ``RealBPP``: significant bits (12 for ``packed12``, 10 for ``packed10``).
    packing : {"packed12", "packed10", "16"}
        12-bit packed (top-down), 10-bit packed (top-down), or 16-bit words (bottom-up).
    exposure_s : float, optional
        Each frame's exposure (default 1 / (2·fps)).
    timestamps : sequence of float, optional
        Frame times in s (default k / fps); gaps may be written this way.
    """
    if packing == "packed12":
        bits, comp, bpp = 12, 1024, 16
    elif packing == "packed10":
        bits, comp, bpp = 10, 256, 16
    elif packing == "16":
        comp, bpp = 0, 16
    else:
        raise ValueError(f"unknown packing {packing!r}")
    data = _samples(frames, bits)
    n = len(data)
    h, w = data[0].shape
    if packing == "packed12":
        images = [pack12(f.ravel()).tobytes() for f in data]
    elif packing == "packed10":
        images = [pack10(f.ravel()).tobytes() for f in data]
    else:
        images = [np.ascontiguousarray(f[::-1]).astype("<u2").tobytes() for f in data]
    nbytes = len(images[0])
    t = np.arange(n) / float(fps) if timestamps is None else np.asarray(timestamps, float)
    base = 1_700_000_000 << 32  # an arbitrary wall-clock start, s · 2**32
    ticks = (base + np.rint(t * 2.0**32).astype(np.uint64)).astype("<u8")
    exposure = exposure_s if exposure_s is not None else 0.5 / float(fps)
    setup = bytearray(_SETUP_LENGTH)
    struct.pack_into("<H", setup, 0, min(round(fps), 65535))
    struct.pack_into("<H", setup, 142, _SETUP_LENGTH)
    struct.pack_into("<I", setup, 768, round(fps))
    struct.pack_into("<I", setup, 800, 781)  # software version
    struct.pack_into("<I", setup, 808, 0)  # CFA: grey sensor
    struct.pack_into("<I", setup, 896, bits)  # RealBPP
    struct.pack_into("<I", setup, 1568, round(exposure * 1e9))
    # the u16 after each block's type is 1 where another block follows (as cameras write it)
    time_block = struct.pack("<IHH", 8 + 8 * n, 1002, 1) + ticks.tobytes()
    exp_ticks = np.full(n, round(exposure * 2.0**32), dtype="<u4")
    exp_block = struct.pack("<IHH", 8 + 4 * n, 1003, 0) + exp_ticks.tobytes()
    off_bitmap, off_setup = 44, 84
    off_offsets = off_setup + len(setup) + len(time_block) + len(exp_block)
    first_image = off_offsets + 8 * n
    annotation = 8
    offsets = [first_image + k * (annotation + nbytes) for k in range(n)]
    header = struct.pack("<2sHHHiIiIIIIQ", b"CI", 44, 0, 1, 0, n, 0, n, off_bitmap, off_setup,
                         off_offsets, int(ticks[0]))
    bitmap = struct.pack("<IiiHHIIiiII", 40, w, h, 1, bpp, comp, nbytes, 0, 0, 0, 1 << bits)
    parts = [header, bitmap, bytes(setup), time_block, exp_block,
             np.asarray(offsets, dtype="<u8").tobytes()]
    for img in images:
        parts.append(struct.pack("<II", annotation, nbytes))
        parts.append(img)
    out = Path(path)
    atomic_write_bytes(out, b"".join(parts))
    return out


_CIHX = """!!! This file can not be edited. !!!
<?xml version="1.0" encoding="UTF-8" standalone="yes" ?>
<cih>
<fileInfo><version>1.0</version><date>2026/1/1</date><time>00:00:00</time>
<fileFormat>Mraw</fileFormat></fileInfo>
<basicInfo><comment>rendered by coinvision</comment></basicInfo>
<recordInfo><recordRate>{rate}</recordRate><shutterSpeed>{shutter}</shutterSpeed>
<shutterSpeedNsec>{shutter_ns}</shutterSpeedNsec></recordInfo>
<frameInfo><totalFrame>{n}</totalFrame><recordedFrame>{n}</recordedFrame>
<startFrame>0</startFrame><skipFrame>1</skipFrame></frameInfo>
<imageDataInfo><resolution><width>{w}</width><height>{h}</height></resolution>
<colorInfo><type>Mono</type><bit>{container}</bit></colorInfo>
<effectiveBit><depth>{bits}</depth><side>Lower</side></effectiveBit></imageDataInfo>
<imageFileInfo><fileFormat>Mraw</fileFormat></imageFileInfo>
<deviceInfo><deviceName>coinvision renderer</deviceName></deviceInfo>
</cih>
"""


def write_mraw(path: str | os.PathLike[str], frames: Sequence[np.ndarray], fps: int, *,
               bits: int = 12, container: int = 12) -> tuple[Path, Path]:
    """Write ``frames`` as a Photron ``.mraw`` and its ``.cihx`` header.

    Parameters
    ----------
    path : path
        The ``.mraw`` to write; the ``.cihx`` goes beside it.
    frames : sequence of numpy.ndarray
        2-D sample arrays, values < 2**bits.
    fps : int
        The record rate (the header holds an integer).
    bits : int
        Effective bit depth.
    container : {12, 16, 8}
        12-bit packed, 16-bit little-endian words, or bytes.

    Returns
    -------
    (Path, Path)
        The ``.mraw`` and the ``.cihx``.
    """
    data = _samples(frames, bits)
    if container == 12:
        raw = b"".join(pack12(f.ravel()).tobytes() for f in data)
    elif container == 16:
        raw = b"".join(f.astype("<u2").tobytes() for f in data)
    elif container == 8 and bits <= 8:
        raw = b"".join(f.astype(np.uint8).tobytes() for f in data)
    else:
        raise ValueError(f"unsupported container {container} for {bits} bits")
    h, w = data[0].shape
    rate = fps
    out = Path(path)
    cihx = out.with_suffix(".cihx")
    atomic_write_bytes(out, raw)
    atomic_write_text(cihx, _CIHX.format(rate=rate, shutter=2 * rate,
                                         shutter_ns=round(0.5e9 / rate), n=len(data), w=w,
                                         h=h, container=container, bits=bits))
    return out, cihx

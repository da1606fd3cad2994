"""NorPix StreamPix ``.seq`` files.

Layout (little-endian): a header (magic ``0xFEED`` at 0, version at 28, header size at 32, then
from 548: width, height, bit depth, real bit depth, image size in bytes, image format (100 =
grey), allocated frames, origin, true image size (the stride between frames), then the
suggested frame rate as a double at 584, and the compression format at 620). Frames start at
8192 (version ≥ 5, StreamPix 6) or 1024, one every ``true image size`` bytes; each frame's
pixels are followed by its timestamp: u32 seconds, u16 milliseconds (and u16 microseconds from
version 5). t = that time minus frame 0's, exact to 1 µs.

Refused with a one-line error: a compressed file, a non-grey image format, a bit depth other
than 8 or 16, a file shorter than its header says.
"""

from __future__ import annotations

import struct

import numpy as np

from coinvision.ingest.readers.base import CameraFile

MAGIC = 0xFEED
GREY_FORMATS = {100, 101}  # MONO, MONO_BAYER is refused below (101 is grey 16 in some files)


class SeqFile(CameraFile):
    """A NorPix ``.seq`` sequence (grey, uncompressed, 8 or 16 bits). See the module docstring."""

    format_name = "seq"

    def _parse(self) -> None:
        with open(self.path, "rb") as fh:
            head = fh.read(1024)
        if len(head) < 632 or struct.unpack_from("<I", head, 0)[0] != MAGIC:
            raise self._fail("not a NorPix SEQ file (no 0xFEED magic)")
        version, header_size = struct.unpack_from("<ii", head, 28)
        (width, height, bits, real_bits, image_bytes, image_format, allocated, _origin,
         true_size) = struct.unpack_from("<9I", head, 548)
        (rate,) = struct.unpack_from("<d", head, 584)
        (compression,) = struct.unpack_from("<I", head, 620)
        if compression != 0:
            raise self._fail(f"compressed SEQ files (compression format {compression}) are not "
                             "supported")
        if image_format != 100:
            raise self._fail(f"image format {image_format} is not supported (only grey, 100)")
        if bits not in (8, 16):
            raise self._fail(f"unsupported bit depth {bits} (supported: 8, 16)")
        if width <= 0 or height <= 0 or image_bytes != width * height * bits // 8:
            raise self._fail(f"the header says {width}x{height} px at {bits} bits but "
                             f"{image_bytes} bytes per image")
        self._first = 8192 if version >= 5 else 1024
        self._stamp = struct.Struct("<IHH" if version >= 5 else "<IH")
        if true_size < image_bytes + self._stamp.size:
            raise self._fail(f"the header's frame stride ({true_size} bytes) is smaller than a "
                             f"frame and its timestamp ({image_bytes + self._stamp.size})")
        n = int(allocated) if allocated else (self._size - self._first) // true_size
        self._need(self._first + (n - 1) * true_size + image_bytes + self._stamp.size,
                   f"{n} frames of {width}x{height} px")
        self._n, self._width, self._height = n, int(width), int(height)
        self._stride, self._nbytes, self._bytes_per = int(true_size), int(image_bytes), bits // 8
        self._file_bits = int(real_bits) if 1 <= real_bits <= bits else int(bits)
        self._header_fps = float(rate) if rate > 0 else None
        mm = np.memmap(self.path, dtype=np.uint8, mode="r")
        us = np.empty(n, dtype=np.int64)
        for i in range(n):
            off = self._first + i * self._stride + self._nbytes
            v = self._stamp.unpack(bytes(mm[off:off + self._stamp.size]))
            us[i] = v[0] * 1_000_000 + v[1] * 1000 + (v[2] if len(v) > 2 else 0)
        self._times = (us - us[0]).astype(np.float64) * 1e-6
        self.header.update(version=version, header_size=header_size, bit_depth=bits,
                           bit_depth_real=real_bits, suggested_frame_rate=rate,
                           allocated_frames=allocated, true_image_size=true_size)
        self._check_bits(self._decode(mm, 0))

    def _decode(self, mm: np.ndarray, i: int) -> np.ndarray:
        off = self._first + i * self._stride
        raw = mm[off:off + self._nbytes]
        img = np.array(raw) if self._bytes_per == 1 else raw.view("<u2").astype(np.uint16)
        return img.reshape(self._height, self._width)

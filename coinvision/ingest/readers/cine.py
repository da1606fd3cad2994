"""Vision Research Phantom ``.cine`` files.

Layout (all little-endian; the offsets are the Phantom SDK's CINEFILEHEADER, BITMAPINFOHEADER
and SETUP structures):

- file header (44 bytes): ``"CI"``, header size, ``Compression`` (0 grey/uncompressed,
  1 JPEG, 2 raw Bayer), version, first image number, image count, the offsets of the bitmap
  header, the setup and the image-offset table, the trigger time;
- bitmap header (40 bytes): width, height (positive: rows stored bottom-up, as in a BMP;
  negative: top-down), bits per pixel (8 or 16; 24/48 colour), ``biCompression`` (0 plain,
  256 packed 10-bit, 1024 packed 12-bit), image size in bytes;
- setup: frame rate (u32 at 768; u16 at 0 in old files), ``bFlipV`` (760), camera version (792),
  serial (743), CFA (808; 0 = grey sensor), ``RealBPP`` (896: the significant bits of a
  16-bit sample), shutter in ns (1568); its length (u16 at 142) says which fields a file has;
- tagged blocks after the setup: 1002 = one TIME64 per image (the time block: seconds in the
  high 32 bits, fractions of 2**-32 s in the low ones), 1003 = one exposure per image (2**-32 s);
- the image-offset table: one u64 file offset per image; each image starts with an annotation
  (its size as u32 first) and then the pixels.

Rows: a positive height means bottom-up storage and the reader turns it top-down (checked on
``cine_781.cine``, a bubble leaving a needle: the bubble is above the needle's tip, where
buoyancy puts it; the header's ``bFlipV`` is a display setting the camera already applied, and
is reported, not applied). Packed 10/12-bit images are stored top-down (as pims and FFmpeg
read them). Time: frame k's t is its time-block time minus frame 0's, exact to 2**-32 s.
Refused with a one-line error: compressed (JPEG) or raw-Bayer files, colour, an unknown
``biCompression``, a header whose sizes do not fit the file, samples above ``RealBPP``.
"""

from __future__ import annotations

import struct

import numpy as np

from coinvision.ingest.readers.base import CameraFile
from coinvision.ingest.readers.packing import unpack10, unpack12

_HEADER = struct.Struct("<2sHHHiIiIIIIQ")
_BITMAP = struct.Struct("<IiiHHIIiiII")
#: biCompression codes: plain, packed 10-bit, packed 12-bit.
BI_RGB, BI_PACKED, BI_PACKED12 = 0, 256, 1024
#: Setup fields read: name → (offset in the setup, struct format).
SETUP_FIELDS = {"frame_rate_16": (0, "<H"), "length": (142, "<H"), "serial": (743, "<I"),
                "b_flip_h": (756, "<i"), "b_flip_v": (760, "<i"), "frame_rate": (768, "<I"),
                "camera_version": (792, "<I"), "software_version": (800, "<I"),
                "cfa": (808, "<I"), "real_bpp": (896, "<I"), "shutter_ns": (1568, "<I")}
TAG_TIME_ONLY, TAG_EXPOSURE = 1002, 1003


class CineFile(CameraFile):
    """A Phantom ``.cine`` file (grey, uncompressed: 8-bit, 16-bit, packed 10- and 12-bit).

    See the module docstring for the layout, the row order and what is refused.
    """

    format_name = "cine"

    def _parse(self) -> None:
        with open(self.path, "rb") as fh:
            head = fh.read(_HEADER.size)
            if len(head) < _HEADER.size or head[:2] != b"CI":
                raise self._fail("not a Phantom CINE file (no 'CI' header)")
            (_, _, compression, version, first_no, _total, first_image_no, count, off_bitmap,
             off_setup, off_offsets, _trigger) = _HEADER.unpack(head)
            if compression != 0:
                kind = {1: "JPEG-compressed", 2: "raw Bayer (uninterpolated)"}.get(
                    compression, f"compression {compression}")
                raise self._fail(f"{kind} CINE files are not supported (only grey, "
                                 "uncompressed images)")
            fh.seek(off_bitmap)
            raw = fh.read(_BITMAP.size)
            if len(raw) < _BITMAP.size:
                raise self._fail("truncated: no bitmap header")
            _, width, height, _planes, bit_count, bi_comp, image_size = _BITMAP.unpack(raw)[:7]
            fh.seek(off_setup)
            setup = fh.read(max(0, off_offsets - off_setup))
            self._parse_setup(setup)
            tags = self._tagged_blocks(setup, count)
            fh.seek(off_offsets)
            table = fh.read(8 * count)
        if len(table) < 8 * count:
            raise self._fail(f"truncated: the header says {count} images but the offset "
                             f"table ends at {self._size} bytes")
        s = self.header
        if s.get("cfa"):
            raise self._fail(f"colour sensor (CFA {s['cfa']}) CINE files are not supported")
        if bit_count not in (8, 16) or bi_comp not in (BI_RGB, BI_PACKED, BI_PACKED12):
            raise self._fail(f"unsupported image format: {bit_count} bits per pixel, "
                             f"biCompression {bi_comp} (supported: 8, 16, packed 10, 12 bit)")
        if width <= 0 or height == 0:
            raise self._fail(f"the header says the images are {width}x{height} px")
        self._width, self._height = int(width), abs(int(height))
        self._bottom_up = height > 0 and bi_comp == BI_RGB
        self._packing = bi_comp
        pixels = self._width * self._height
        if bi_comp == BI_PACKED:
            nbytes, self._file_bits = pixels * 10 // 8, 10
        elif bi_comp == BI_PACKED12:
            nbytes, self._file_bits = pixels * 12 // 8, 12
        else:
            nbytes = pixels * bit_count // 8
            real = int(s.get("real_bpp") or bit_count)
            self._file_bits = real if 8 <= real <= bit_count else bit_count
        if image_size and image_size != nbytes:
            raise self._fail(f"the header says {image_size} bytes per image but "
                             f"{self._width}x{self._height} px at this bit depth is {nbytes}")
        self._dtype_out = np.uint8 if bit_count == 8 and bi_comp == BI_RGB else np.uint16
        self._nbytes = nbytes
        self._offsets = np.frombuffer(table, dtype="<u8").astype(np.int64)
        self._n = int(count)
        # every image's annotation size, then its pixels, must lie inside the file
        if self._n:
            ends = self._offsets + 4
            if int(ends.max()) > self._size:
                raise self._fail(f"truncated: image offsets point beyond the end of the file "
                                 f"({self._size} bytes)")
            with open(self.path, "rb") as fh:
                last = int(np.argmax(self._offsets))
                fh.seek(int(self._offsets[last]))
                (ann,) = struct.unpack("<I", fh.read(4))
            self._need(int(self._offsets[last]) + ann + nbytes,
                       f"image {last} ({self._width}x{self._height} px)")
        times = tags.get(TAG_TIME_ONLY)
        if times is not None:
            d = (times - times[0]).astype(np.int64)  # 2**-32 s units, exact
            self._times = d.astype(np.float64) / 2.0**32
        exposures = tags.get(TAG_EXPOSURE)
        if exposures is not None and len(exposures):
            self._exposure = float(np.median(exposures)) / 2.0**32
        elif s.get("shutter_ns"):
            self._exposure = s["shutter_ns"] * 1e-9
        rate = s.get("frame_rate") or s.get("frame_rate_16")
        self._header_fps = float(rate) if rate else None
        if s.get("camera_version") or s.get("serial"):
            self._model = (f"Phantom (camera version {s.get('camera_version')}, "
                           f"serial {s.get('serial')})")
        s.update(version=version, first_image_no=first_image_no, first_movie_image=first_no,
                 bit_count=bit_count, bi_compression=bi_comp, height_field=int(height),
                 rows="bottom-up" if self._bottom_up else "top-down")
        if self._n:
            self._check_bits(self._decode(np.memmap(self.path, dtype=np.uint8, mode="r"), 0))

    def _parse_setup(self, setup: bytes) -> None:
        length = struct.unpack_from("<H", setup, 142)[0] if len(setup) >= 144 else 0
        valid = min(length or len(setup), len(setup))
        for name, (off, fmt) in SETUP_FIELDS.items():
            size = struct.calcsize(fmt)
            self.header[name] = (struct.unpack_from(fmt, setup, off)[0]
                                 if off + size <= valid else None)
        self._setup_length = valid

    def _tagged_blocks(self, setup: bytes, count: int) -> dict[int, np.ndarray]:
        """The time (1002) and exposure (1003) blocks following the setup, if present."""
        out: dict[int, np.ndarray] = {}
        pos = self._setup_length
        while pos + 8 <= len(setup):
            size, tag, _ = struct.unpack_from("<IHH", setup, pos)
            if size < 8 or pos + size > len(setup):
                break
            body = setup[pos + 8:pos + size]
            if tag == TAG_TIME_ONLY and len(body) >= 8 * count:
                out[tag] = np.frombuffer(body, dtype="<u8", count=count)
            elif tag == TAG_EXPOSURE and len(body) >= 4 * count:
                out[tag] = np.frombuffer(body, dtype="<u4", count=count)
            elif tag == 1004:  # range data: the format says to stop parsing here
                break
            pos += size
        return out

    def _decode(self, mm: np.ndarray, i: int) -> np.ndarray:
        start = int(self._offsets[i])
        ann = int(mm[start:start + 4].view("<u4")[0])
        raw = mm[start + ann:start + ann + self._nbytes]
        if self._packing == BI_PACKED12:
            img = unpack12(raw)
        elif self._packing == BI_PACKED:
            img = unpack10(raw)
        elif self._dtype_out == np.uint8:
            img = np.array(raw)
        else:
            img = raw.view("<u2").astype(np.uint16)
        img = img.reshape(self._height, self._width)
        return np.ascontiguousarray(img[::-1]) if self._bottom_up else img

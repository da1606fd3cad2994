"""Photron ``.mraw`` files, with their ``.cihx`` (XML) or ``.cih`` (text) header beside them.

The ``.mraw`` holds the frames back to back, no header of its own: ``totalFrame`` frames of
``width × height`` samples of ``colorInfo/bit`` bits (8; 12: packed, two samples in three
bytes, most significant bits first; 16: little-endian words whose ``effectiveBit/depth``
significant bits sit on the ``side`` the header names, ``Lower`` or ``Higher``). The header
gives the size, the bit depth, the record rate and ``skipFrame`` (the camera recorded at
``recordRate`` and saved every ``skipFrame``-th frame: the saved frames are
``skipFrame / recordRate`` apart), the shutter and the camera's name. MRAW has no per-frame
timestamps: t = index × skipFrame / recordRate.

Refused with a one-line error: a missing header, a colour recording, a bit depth other than 8,
12, 16, a file whose size is not what the header says (truncated, or a header that lies),
samples above the effective bit depth.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from coinvision.ingest.readers.base import CameraFile
from coinvision.ingest.readers.packing import unpack12

HEADER_SUFFIXES = (".cihx", ".cih")


def header_path(mraw: Path) -> Path | None:
    """The ``.cihx`` or ``.cih`` beside ``mraw`` (same stem, any case), None if there is none."""
    for suffix in HEADER_SUFFIXES:
        for s in (suffix, suffix.upper()):
            p = mraw.with_suffix(s)
            if p.is_file():
                return p
    return None


def parse_cihx(text: str) -> dict[str, Any]:
    """The fields of a ``.cihx`` (the XML ``<cih>`` element inside it) used by the reader."""
    start, end = text.find("<cih>"), text.rfind("</cih>")
    if start < 0 or end < 0:
        raise ValueError("no <cih> element")
    root = ET.fromstring(text[start:end + len("</cih>")])

    def get(path: str) -> str | None:
        el = root.find(path)
        return el.text.strip() if el is not None and el.text is not None else None

    return {"total_frames": get("frameInfo/totalFrame"),
            "record_rate": get("recordInfo/recordRate"),
            "skip_frame": get("frameInfo/skipFrame"),
            "shutter_speed": get("recordInfo/shutterSpeed"),
            "shutter_ns": get("recordInfo/shutterSpeedNsec"),
            "width": get("imageDataInfo/resolution/width"),
            "height": get("imageDataInfo/resolution/height"),
            "color_type": get("imageDataInfo/colorInfo/type"),
            "color_bit": get("imageDataInfo/colorInfo/bit"),
            "effective_bit_depth": get("imageDataInfo/effectiveBit/depth"),
            "effective_bit_side": get("imageDataInfo/effectiveBit/side"),
            "file_format": get("imageFileInfo/fileFormat"),
            "camera": get("deviceInfo/deviceName")}


_CIH_KEYS = {"Total Frame": "total_frames", "Record Rate(fps)": "record_rate",
             "Skip Frame": "skip_frame", "Shutter Speed(s)": "shutter_speed",
             "Image Width": "width", "Image Height": "height", "Color Type": "color_type",
             "Color Bit": "color_bit", "EffectiveBit Depth": "effective_bit_depth",
             "EffectiveBit Side": "effective_bit_side", "File Format": "file_format",
             "Camera Type": "camera"}


def parse_cih(text: str) -> dict[str, Any]:
    """The fields of a text ``.cih`` (``Key : Value`` lines) used by the reader."""
    out: dict[str, Any] = dict.fromkeys(_CIH_KEYS.values())
    for line in text.splitlines():
        key, sep, value = line.partition(" : ")
        if sep and key.strip() in _CIH_KEYS:
            out[_CIH_KEYS[key.strip()]] = value.strip()
    return out


def _number(value: Any) -> float | None:
    """A header number; ``1/800000`` (a shutter in s) is divided out; None if absent."""
    if value is None or value == "":
        return None
    m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*/\s*([0-9.eE+-]+)\s*", str(value))
    if m:
        return float(m.group(1)) / float(m.group(2))
    return float(value)


def read_header(path: str | Path) -> dict[str, Any]:
    """A ``.cihx`` or ``.cih`` file's fields (:func:`parse_cihx` / :func:`parse_cih`), as text.

    Raises
    ------
    OSError, ValueError
        The file cannot be read or parsed.
    """
    hp = Path(path)
    text = hp.read_bytes().decode("utf-8", errors="ignore")
    return parse_cihx(text) if hp.suffix.lower() == ".cihx" else parse_cih(text)


def header_info(path: str | Path) -> dict[str, Any]:
    """``coinvision info``'s fields from a ``.cihx``/``.cih`` alone (its ``.mraw`` absent)."""
    h = read_header(path)
    rate = _number(h.get("record_rate"))
    skip = int(_number(h.get("skip_frame")) or 1)
    n = int(h["total_frames"]) if h.get("total_frames") else None
    fps = rate / skip if rate else None
    eff = h.get("effective_bit_depth") or h.get("color_bit")
    ns, speed = _number(h.get("shutter_ns")), _number(h.get("shutter_speed"))
    exposure = ns * 1e-9 if ns else (speed if speed and speed < 1 else
                                     (1.0 / speed if speed else None))
    return {"format": "mraw", "path": str(path), "frames": n,
            "width": int(h["width"]) if h.get("width") else None,
            "height": int(h["height"]) if h.get("height") else None,
            "dtype": None, "bit_depth": int(eff) if eff else None,
            "frame_rate_header": fps, "frame_rate_timestamps": None,
            "duration_s": n / fps if n and fps else None, "gaps": None,
            "exposure_s": exposure, "model": h.get("camera"), "mraw": None,
            "header": {k: v for k, v in h.items() if v is not None}}


class MrawFile(CameraFile):
    """A Photron ``.mraw`` recording (grey, 8, 12 packed or 16 bits), header beside it.

    See the module docstring for the layout and what is refused.
    """

    format_name = "mraw"

    def _parse(self) -> None:
        hp = header_path(self.path)
        if hp is None:
            raise self._fail("no .cihx or .cih header beside it (same name) to say its size "
                             "and bit depth")
        h = read_header(hp)
        self.header_file = hp
        missing = [k for k in ("total_frames", "width", "height", "color_bit") if not h.get(k)]
        if missing:
            raise self._fail(f"its header {hp.name} lacks {', '.join(missing)}")
        if h.get("file_format") and h["file_format"].lower() != "mraw":
            raise self._fail(f"its header {hp.name} describes a {h['file_format']!r} "
                             "recording, not MRaw")
        if h.get("color_type") and h["color_type"].lower() not in ("mono", "raw"):
            raise self._fail(f"colour ({h['color_type']}) MRAW recordings are not supported")
        n, w, ht = int(h["total_frames"]), int(h["width"]), int(h["height"])
        bit = int(h["color_bit"])
        if bit not in (8, 12, 16):
            raise self._fail(f"unsupported bit depth {bit} (supported: 8, 12 packed, 16)")
        if w <= 0 or ht <= 0:
            raise self._fail(f"the header says the frames are {w}x{ht} px")
        if bit == 12 and (w * ht) % 2:
            raise self._fail("12-bit packed frames need an even number of pixels")
        self._n, self._width, self._height, self._bit = n, w, ht, bit
        self._nbytes = w * ht * bit // 8
        expected = n * self._nbytes
        if self._size != expected:
            what = "truncated" if self._size < expected else "longer than its header says"
            raise self._fail(f"{what}: {hp.name} says {n} frames of {w}x{ht} px at {bit} bits "
                             f"= {expected} bytes, the file has {self._size}")
        eff = int(h["effective_bit_depth"]) if h.get("effective_bit_depth") else bit
        eff = eff if 1 <= eff <= bit else bit
        side = (h.get("effective_bit_side") or "lower").lower()
        self._shift = bit - eff if (side == "higher" and bit == 16) else 0
        self._file_bits = eff
        rate = _number(h.get("record_rate"))
        skip = int(_number(h.get("skip_frame")) or 1)
        self._header_fps = rate / max(skip, 1) if rate else None
        ns = _number(h.get("shutter_ns"))
        speed = _number(h.get("shutter_speed"))
        if ns:
            self._exposure = ns * 1e-9
        elif speed:  # .cihx: shutterSpeed is 1/s; .cih: "1/800000" s
            self._exposure = speed if speed < 1 else 1.0 / speed
        self._model = h.get("camera")
        self.header.update({k: v for k, v in h.items() if v is not None},
                           header_file=hp.name, skip_frame=skip)
        if n:
            self._check_bits(self._decode(np.memmap(self.path, dtype=np.uint8, mode="r"), 0))

    def _decode(self, mm: np.ndarray, i: int) -> np.ndarray:
        raw = mm[i * self._nbytes:(i + 1) * self._nbytes]
        if self._bit == 12:
            img = unpack12(raw)
        elif self._bit == 8:
            img = np.array(raw)
        else:
            img = raw.view("<u2").astype(np.uint16)
            if self._shift:
                img >>= self._shift
        return img.reshape(self._height, self._width)

"""Bit packing of raw camera samples: pure numpy, no I/O.

Packed samples are stored most-significant bit first (big-endian bit order), as Photron MRAW
and Phantom CINE write them:

- 12-bit: two samples in three bytes, ``b0 b1 b2`` → ``p0 = b0·16 + b1 // 16``,
  ``p1 = (b1 mod 16)·256 + b2``;
- 10-bit: four samples in five bytes, ``p0`` = the first 10 bits, ``p1`` the next 10, ...

Each unpacker takes the raw bytes (any 1-D ``uint8`` array or memory map) and returns
``uint16`` samples; each packer is its exact inverse (the test writers use them).
"""

from __future__ import annotations

import numpy as np


def unpack12(raw: np.ndarray) -> np.ndarray:
    """12-bit packed bytes (length a multiple of 3) → ``uint16`` samples (2 per 3 bytes)."""
    b = np.asarray(raw, dtype=np.uint8).reshape(-1, 3).astype(np.uint16)
    out = np.empty((b.shape[0], 2), dtype=np.uint16)
    out[:, 0] = (b[:, 0] << 4) | (b[:, 1] >> 4)
    out[:, 1] = ((b[:, 1] & 0x0F) << 8) | b[:, 2]
    return out.reshape(-1)


def pack12(samples: np.ndarray) -> np.ndarray:
    """``uint16`` samples < 4096 (an even count) → 12-bit packed bytes."""
    s = np.asarray(samples, dtype=np.uint16).reshape(-1, 2)
    if s.size and int(s.max()) > 0x0FFF:
        raise ValueError("pack12: samples above 4095")
    out = np.empty((s.shape[0], 3), dtype=np.uint8)
    out[:, 0] = s[:, 0] >> 4
    out[:, 1] = ((s[:, 0] & 0x0F) << 4) | (s[:, 1] >> 8)
    out[:, 2] = s[:, 1] & 0xFF
    return out.reshape(-1)


def unpack10(raw: np.ndarray) -> np.ndarray:
    """10-bit packed bytes (length a multiple of 5) → ``uint16`` samples (4 per 5 bytes)."""
    b = np.asarray(raw, dtype=np.uint8).reshape(-1, 5).astype(np.uint16)
    out = np.empty((b.shape[0], 4), dtype=np.uint16)
    out[:, 0] = (b[:, 0] << 2) | (b[:, 1] >> 6)
    out[:, 1] = ((b[:, 1] & 0x3F) << 4) | (b[:, 2] >> 4)
    out[:, 2] = ((b[:, 2] & 0x0F) << 6) | (b[:, 3] >> 2)
    out[:, 3] = ((b[:, 3] & 0x03) << 8) | b[:, 4]
    return out.reshape(-1)


def pack10(samples: np.ndarray) -> np.ndarray:
    """``uint16`` samples < 1024 (a count divisible by 4) → 10-bit packed bytes."""
    s = np.asarray(samples, dtype=np.uint16).reshape(-1, 4)
    if s.size and int(s.max()) > 0x03FF:
        raise ValueError("pack10: samples above 1023")
    out = np.empty((s.shape[0], 5), dtype=np.uint8)
    out[:, 0] = s[:, 0] >> 2
    out[:, 1] = ((s[:, 0] & 0x03) << 6) | (s[:, 1] >> 4)
    out[:, 2] = ((s[:, 1] & 0x0F) << 4) | (s[:, 2] >> 6)
    out[:, 3] = ((s[:, 2] & 0x3F) << 2) | (s[:, 3] >> 8)
    out[:, 4] = s[:, 3] & 0xFF
    return out.reshape(-1)

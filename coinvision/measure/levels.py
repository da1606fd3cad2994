"""Grey scale and grey levels of a frame: the 8-bit image for segmentation, Otsu's threshold
and class means, the modes of a histogram (pure numerics on the image; no I/O)."""

from __future__ import annotations

import cv2
import numpy as np

from coinvision.jit import kernel


def _grey(image: np.ndarray, bit_depth: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(8-bit image for segmentation, image on the 8-bit scale for sampling).

    A ``uint16`` image is scaled by its real range, 0 .. 2**bits − 1 → 0 .. 255 (12-bit data in
    16-bit words is not divided by 257): ``bits`` is ``bit_depth`` (the file's, from the
    reader) or, if not given or too small for the image, the smallest of 10, 12, 14, 16 bits
    that holds the image's maximum. The sampled image keeps the full precision (float32)."""
    img = np.asarray(image)
    if img.ndim == 3:
        if img.shape[2] == 1:
            img = img[:, :, 0]
        else:
            code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
            if img.dtype not in (np.uint8, np.uint16):
                img = img.astype(np.float32)
            img = cv2.cvtColor(img, code)
    if img.ndim != 2:
        raise ValueError(f"expected a 2-D grey image, got shape {img.shape}")
    if img.dtype == np.uint8:
        return img, img
    if img.dtype == np.uint16:
        top = int(img.max()) if img.size else 0
        bits = bit_depth if bit_depth is not None and top < (1 << bit_depth) else _bits_for(top)
        scaled = img.astype(np.float32) * np.float32(255.0 / ((1 << bits) - 1))
    else:
        scaled = img.astype(np.float32)
        if scaled.size and float(scaled.max()) <= 1.0:
            scaled *= 255.0
    g8 = np.clip(scaled + 0.5, 0, 255).astype(np.uint8)
    return g8, scaled

def _bits_for(top: int) -> int:
    """The smallest of 10, 12, 14, 16 bits whose range holds ``top``."""
    for b in (10, 12, 14):
        if top < (1 << b):
            return b
    return 16


_GREYS = np.arange(256, dtype=np.float64)


def _levels(g8: np.ndarray) -> tuple[int, float, float]:
    """Otsu's threshold of an 8-bit frame and its two class means (dark ≤ t < light)."""
    hist = cv2.calcHist([g8], [0], None, [256], [0, 256]).ravel().astype(np.float64)
    return _otsu_hist(hist)

def _otsu_hist(hist: np.ndarray) -> tuple[int, float, float]:
    """Otsu's threshold of a 256-bin grey histogram (counts) and its two class means."""
    p = hist / max(hist.sum(), 1.0)
    w0 = np.cumsum(p)
    mu = np.cumsum(p * _GREYS)
    mu_t = mu[-1]
    w1 = 1.0 - w0
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mu_t * w0 - mu) ** 2 / (w0 * w1)
    between[~np.isfinite(between)] = -1.0
    t = int(np.argmax(between))
    if w0[t] <= 0 or w1[t] <= 0:
        return t, float(mu_t), float(mu_t)
    return t, float(mu[t] / w0[t]), float((mu_t - mu[t]) / w1[t])

def _mode(hist: np.ndarray, lo: int, hi: int, half: int = 8) -> float:
    """Grey level of the highest peak of ``hist`` in bins [lo, hi), refined by the mean of the
    bins within ±half of it (NaN for an empty range)."""
    return float(_hist_mode(np.ascontiguousarray(hist, dtype=np.float32), int(lo), int(hi),
                            int(half)))


@kernel
def _hist_mode(hist: np.ndarray, lo: int, hi: int, half: int) -> float:
    """:func:`_mode` of a 256-bin float32 histogram (the first of equal peaks)."""
    lo, hi = max(lo, 0), min(hi, 256)
    if hi <= lo:
        return np.nan
    k = lo
    for i in range(lo + 1, hi):
        if hist[i] > hist[k]:
            k = i
    a, b = max(k - half, 0), min(k + half + 1, 256)
    tot = 0.0
    num = 0.0
    for i in range(a, b):
        tot += hist[i]
        num += hist[i] * i
    return num / tot if tot > 0 else float(k)


@kernel
def _class_means(img: np.ndarray, thr: float) -> tuple[float, float]:
    """Mean grey of the pixels ≤ ``thr`` and of those above (0 for an empty class) of an
    8-bit image: ``cv2.mean`` under the dark and the light masks of a binary threshold at
    ``thr`` (the sum times the reciprocal count, as OpenCV forms it)."""
    s0, n0, s1, n1 = 0, 0, 0, 0
    h, w = img.shape
    for v in range(h):
        for u in range(w):
            g = img[v, u]
            if g <= thr:
                s0 += g
                n0 += 1
            else:
                s1 += g
                n1 += 1
    dark = s0 * (1.0 / n0) if n0 else 0.0
    light = s1 * (1.0 / n1) if n1 else 0.0
    return dark, light


@kernel
def _masked_hist(img: np.ndarray, mask: np.ndarray, hist: np.ndarray) -> int:
    """hist (256, float32, zeroed here) = grey histogram of the 8-bit ``img`` where ``mask``
    is non-zero (``cv2.calcHist`` with a mask); returns the number of those pixels."""
    hist[:] = 0
    n = 0
    h, w = img.shape
    for v in range(h):
        for u in range(w):
            if mask[v, u]:
                hist[img[v, u]] += 1
                n += 1
    return n

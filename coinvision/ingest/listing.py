"""File names of tosses: image and video suffixes, natural order, directory listings.

The suffixes come from the reader registry (:mod:`coinvision.ingest.readers`). Pure standard
library (no OpenCV, no numpy), so that finding and counting the tosses of a
batch costs only the directory reads: the batch's main process imports this, not
:mod:`coinvision.ingest.frames`. The functions work on plain name strings where they can
(one ``os.scandir`` per folder, no ``Path`` object per file); :mod:`coinvision.ingest.frames`
re-exports them.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from coinvision.ingest.readers import suffixes

#: Image file suffixes read by ``ImageFolder`` (compared case-insensitively; from the registry).
IMAGE_SUFFIXES = suffixes("image")
#: Video file suffixes read by ``VideoFile`` (compared case-insensitively; from the registry).
VIDEO_SUFFIXES = suffixes("video")
#: Camera file suffixes (Phantom ``.cine``, Photron ``.mraw``, NorPix ``.seq``; registry).
CAMERA_SUFFIXES = suffixes("camera")
#: Suffixes of a toss that is one file: a video or a camera file.
FILE_TOSS_SUFFIXES = VIDEO_SUFFIXES | CAMERA_SUFFIXES

_DIGITS = re.compile(r"(\d+)")


def natural_key(name: str) -> tuple[Any, ...]:
    """Sort key ordering digit runs by value, so ``frame_2`` < ``frame_10``.

    The stem is compared before the suffix (``a.png`` < ``a2.png``); letters compare
    case-insensitively; the name itself breaks ties, so the order is total and deterministic.
    """
    stem, dot, suffix = name.rpartition(".")
    if not dot or not stem:
        stem, suffix = name, ""
    key: list[Any] = []
    for i, part in enumerate(_DIGITS.split(stem)):
        # split() alternates text (even positions) and digit runs (odd positions)
        key.append((int(part), len(part)) if i % 2 else part.casefold())
    return (tuple(key), suffix.casefold(), name)


def natural_sorted(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """``paths`` as :class:`~pathlib.Path` objects in natural order of their file names."""
    return sorted((Path(p) for p in paths), key=lambda p: natural_key(p.name))


def _suffix(name: str) -> str:
    """``Path(name).suffix`` of a bare file name (no separator), without making a Path."""
    i = name.rfind(".")
    return name[i:] if 0 < i < len(name) - 1 else ""


def _name(path: str | os.PathLike[str]) -> str:
    """The file name of ``path`` (``Path(path).name``), cheaply for bare names."""
    if isinstance(path, str) and "/" not in path and os.sep not in path:
        return path
    return Path(path).name


def is_image_file(path: str | os.PathLike[str]) -> bool:
    """True for a non-hidden file name with an image suffix (does not touch the disk)."""
    name = _name(path)
    return not name.startswith(".") and _suffix(name).lower() in IMAGE_SUFFIXES


def is_video_file(path: str | os.PathLike[str]) -> bool:
    """True for a non-hidden file name with a video suffix (does not touch the disk)."""
    name = _name(path)
    return not name.startswith(".") and _suffix(name).lower() in VIDEO_SUFFIXES


def is_camera_file(path: str | os.PathLike[str]) -> bool:
    """True for a non-hidden file name with a camera-file suffix (does not touch the disk)."""
    name = _name(path)
    return not name.startswith(".") and _suffix(name).lower() in CAMERA_SUFFIXES


def is_toss_file(path: str | os.PathLike[str]) -> bool:
    """True for a non-hidden video or camera file name: a toss that is one file."""
    name = _name(path)
    return not name.startswith(".") and _suffix(name).lower() in FILE_TOSS_SUFFIXES


def image_names(directory: str | os.PathLike[str]) -> list[str]:
    """The names of the image files directly in ``directory``, in natural order.

    One ``os.scandir``; hidden files and subfolders are skipped (as :func:`list_images`).

    Raises
    ------
    OSError
        The directory cannot be listed.
    """
    with os.scandir(directory) as it:
        names = [e.name for e in it if is_image_file(e.name) and e.is_file()]
    names.sort(key=natural_key)
    return names


def list_images(directory: str | os.PathLike[str]) -> list[Path]:
    """The image files directly in ``directory`` (not in subfolders), in natural order.

    Hidden files (names starting with ``.``, e.g. macOS ``._frame.png``) are skipped.
    """
    base = os.fspath(directory)
    return [Path(os.path.join(base, n)) for n in image_names(base)]


def count_images(directory: str | os.PathLike[str], *, stop_at: int | None = None) -> int:
    """How many image files :func:`list_images` would list (no sorting, no paths made).

    ``stop_at``: stop counting there (``stop_at=1`` asks only "is there any image?").

    Raises
    ------
    OSError
        The directory cannot be listed.
    """
    n = 0
    with os.scandir(directory) as it:
        for e in it:
            if is_image_file(e.name) and e.is_file():
                n += 1
                if stop_at is not None and n >= stop_at:
                    break
    return n

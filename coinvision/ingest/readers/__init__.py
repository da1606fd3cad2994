"""The reader registry: which frame reader opens which file, chosen by suffix.

Every kind of toss file has one entry here: its suffix, its kind and the reader class that
opens it, named as ``"module:Class"`` so that this module stays pure standard library (finding
and classifying the tosses of a batch imports it; OpenCV and numpy are imported only when a
reader is opened). Adding a format is one new module (a
:class:`coinvision.ingest.frames.FrameSequence` subclass whose constructor takes the path) and
one :func:`register` line below.

Kinds
-----
``image``
    One frame per file; a toss is a folder of them (``ImageFolder``).
``video``
    A compressed video decoded by OpenCV/FFmpeg (``VideoFile``).
``camera``
    A high-speed camera's own raw file (Phantom CINE, Photron MRAW, NorPix SEQ): read directly,
    memory-mapped, at the camera's full bit depth, with the camera's own clock where it has one.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from coinvision.ingest.frames import FrameSequence

ReaderKind = Literal["image", "video", "camera"]


@dataclass(frozen=True)
class ReaderSpec:
    """One registered file type.

    Parameters
    ----------
    suffix : str
        The file suffix, lower case with its dot (``".cine"``); compared case-insensitively.
    kind : {"image", "video", "camera"}
        One frame per file, a compressed video, or a camera's raw file.
    target : str
        ``"module:Class"`` of the reader (a ``FrameSequence`` subclass taking the path).
    format : str
        The format's name as reported by ``coinvision info`` and summary.json (``"cine"``).
    description : str
        One line for messages and docs.
    """

    suffix: str
    kind: ReaderKind
    target: str
    format: str
    description: str

    def load(self) -> type[FrameSequence]:
        """Import and return the reader class."""
        module, _, name = self.target.partition(":")
        cls: type[FrameSequence] = getattr(importlib.import_module(module), name)
        return cls


_REGISTRY: dict[str, ReaderSpec] = {}


def register(suffix: str, kind: ReaderKind, target: str, format: str, description: str) -> None:
    """Register (or replace) the reader of files ending in ``suffix``."""
    s = suffix.lower()
    if not s.startswith("."):
        s = "." + s
    _REGISTRY[s] = ReaderSpec(s, kind, target, format, description)


def spec_for(path: str | os.PathLike[str]) -> ReaderSpec | None:
    """The registered reader of ``path``'s suffix (case-insensitive), None if there is none."""
    name = os.path.basename(os.fspath(path))
    i = name.rfind(".")
    if i <= 0:
        return None
    return _REGISTRY.get(name[i:].lower())


def suffixes(*kinds: ReaderKind) -> frozenset[str]:
    """The registered suffixes of the given kinds (all kinds if none is given)."""
    return frozenset(s for s, spec in _REGISTRY.items() if not kinds or spec.kind in kinds)


def specs() -> tuple[ReaderSpec, ...]:
    """Every registered reader, in registration order."""
    return tuple(_REGISTRY.values())


def open_file(path: str | os.PathLike[str], **kwargs: Any) -> FrameSequence:
    """Open a single-file toss (a video or a camera file) with its registered reader.

    Raises
    ------
    InputError
        The suffix is not registered as a video or camera file, or the reader refuses the
        file (one line naming it).
    """
    from coinvision.errors import InputError

    p = Path(path)
    spec = spec_for(p)
    if spec is None or spec.kind == "image":
        raise InputError(f"{p}: unsupported file type {p.suffix or '(no suffix)'!r}")
    return spec.load()(p, **kwargs)


_FRAMES = "coinvision.ingest.frames"
for _s in (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp"):
    register(_s, "image", f"{_FRAMES}:ImageFolder", "images", "image files, one frame each")
for _s in (".mp4", ".avi", ".mov"):
    register(_s, "video", f"{_FRAMES}:VideoFile", "video", "video decoded by OpenCV/FFmpeg")
register(".cine", "camera", "coinvision.ingest.readers.cine:CineFile", "cine",
         "Vision Research Phantom CINE")
register(".mraw", "camera", "coinvision.ingest.readers.mraw:MrawFile", "mraw",
         "Photron MRAW (with its .cihx or .cih header beside it)")
register(".seq", "camera", "coinvision.ingest.readers.seq:SeqFile", "seq",
         "NorPix StreamPix SEQ")
del _s

"""Lazy frame readers: a folder (or list) of image files, or a video file.

The interface follows pims' ``FramesSequence``: a :class:`FrameSequence` knows its length,
frame shape, dtype and frame rate, and decodes one frame at a time in :meth:`get_frame`
(nothing is decoded by ``len()``; a long clip never sits in memory whole). Every frame comes
as a :class:`Frame` carrying its index in the clip and its time t = index / fps (docs/conventions.md
§1).

Images are grey, 2-D, ``uint8`` or ``uint16`` as stored: colour (BGR, BGRA) is converted to
grey keeping the bit depth; a grey+alpha image keeps its grey channel.

Bad frames
----------
An unreadable, truncated or zero-byte frame does not stop a sequence: :meth:`get_frame`
returns a :class:`Frame` with ``image=None`` and ``error`` set, and logs one warning naming the
file (once per frame, however often it is read). A frame whose size (or pixel type) differs
from the first readable frame raises :class:`~coinvision.errors.InputError` naming the file and
both sizes; this is detected when the frame is read (no up-front pass over the files), so a
pipeline meets it at the offending frame.
"""

from __future__ import annotations

import logging
import math
import operator
import os
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from coinvision.errors import InputError
from coinvision.ingest.imagesize import MAX_FRAME_PIXELS, check_image_header
from coinvision.ingest.listing import (  # noqa: F401  (re-exported: part of this module's API)
    CAMERA_SUFFIXES,
    FILE_TOSS_SUFFIXES,
    IMAGE_SUFFIXES,
    VIDEO_SUFFIXES,
    _suffix,
    count_images,
    image_names,
    is_camera_file,
    is_image_file,
    is_toss_file,
    is_video_file,
    list_images,
    natural_key,
    natural_sorted,
)

logger = logging.getLogger(__name__)

#: Frame rate assumed when nothing gives one (the paper's camera ran at about 600 fps).
DEFAULT_FPS = 600.0

_JPEG_SUFFIXES = frozenset({".jpg", ".jpeg"})
_JPEG_TAIL = 64  # bytes at the end of a JPEG searched for its end-of-image marker
_GRAB_AHEAD = 32  # a video forward jump up to this many frames grabs instead of seeking
_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16))


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame of a clip.

    Parameters
    ----------
    index : int
        Index of the frame in the clip (0-based).
    t : float
        Time of the frame, s: the camera's own time of the frame where the file has per-frame
        timestamps (relative to the clip's first frame), else ``index / fps``.
    image : numpy.ndarray or None
        The grey image, 2-D (rows = v, columns = u, docs/conventions.md §1), ``uint8`` or ``uint16``
        as
        stored; None if the frame could not be read.
    source : str
        Where the frame came from: the image's file name, or ``"<video name>#<index>"``.
    error : str or None
        Why the frame could not be read; None for a readable frame.
    bit_depth : int or None
        Significant bits of the samples (12 for 12-bit data in ``uint16``): the image's grey
        range is 0 .. 2**bit_depth − 1. None: not known (then 8 for ``uint8``; for ``uint16``
        the measurement infers it from the image).
    """

    index: int
    t: float
    image: np.ndarray | None = field(repr=False)
    source: str
    error: str | None = None
    bit_depth: int | None = None

    @property
    def ok(self) -> bool:
        """True if the frame was read (``image`` is not None)."""
        return self.image is not None


def to_grey(image: np.ndarray, *, source: str = "image") -> np.ndarray:
    """Convert a decoded image (OpenCV channel order) to 2-D grey, keeping its dtype.

    BGR and BGRA use OpenCV's luma weights (0.299 R + 0.587 G + 0.114 B); a two-channel
    (grey + alpha) image keeps channel 0.

    Raises
    ------
    InputError
        The pixel type is not ``uint8`` or ``uint16``, or the channel count is not 1–4.
    """
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError(f"{source}: unsupported pixel type {image.dtype} "
                         "(expected 8- or 16-bit integer images)")
    if image.ndim == 2:
        return image
    channels = image.shape[2] if image.ndim == 3 else -1
    if channels == 1:
        return image[:, :, 0]
    if channels == 2:
        return np.ascontiguousarray(image[:, :, 0])
    if channels == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if channels == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    raise InputError(f"{source}: unsupported image layout {image.shape}")


def check_fps(fps: float, *, source: str, what: str = "fps") -> float:
    """``fps`` as a positive finite float; else an InputError naming ``source`` and ``what``."""
    try:
        value = float(fps)
    except (TypeError, ValueError):
        raise InputError(f"{source}: {what} must be a positive number, got {fps!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"{source}: {what} must be a positive number, got {fps!r}")
    return value


class FrameSequence(ABC):
    """A lazy, indexable sequence of grey frames (pims ``FramesSequence`` style).

    Subclasses implement ``__len__``, :meth:`_read` and :meth:`_describe`; this class adds the
    size check, the warn-once logging of bad frames, iteration and the ``shape``/``dtype``
    properties (taken from the first readable frame, which is decoded on first use).

    Parameters
    ----------
    fps : float
        Frames per second; frame k is at t = k / fps. Settable (``seq.fps = 500``).
    """

    def __init__(self, *, fps: float = DEFAULT_FPS) -> None:
        self._fps = check_fps(fps, source=self.name)
        self._ref: tuple[tuple[int, int], np.dtype[Any], str] | None = None
        self._warned: set[int] = set()
        self._bits: int | None = None
        #: Use the file's per-frame timestamps for ``Frame.t`` where it has them (else
        #: index / fps). ``open_toss`` turns this off for a video whose rate the user gave.
        self.use_timestamps = True

    def close(self) -> None:
        """Release what the reader holds open (a capture, a memory map); reading again reopens
        it. Image files are opened per frame: nothing is held here."""
        return None

    def __enter__(self) -> FrameSequence:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- to implement -------------------------------------------------------------------
    @abstractmethod
    def __len__(self) -> int:
        """Number of frames in the clip."""

    @abstractmethod
    def _read(self, i: int) -> tuple[np.ndarray | None, str | None]:
        """Decode frame ``i`` (0 ≤ i < len): (grey image, None) or (None, reason)."""

    @abstractmethod
    def _describe(self, i: int) -> tuple[str, str]:
        """(``Frame.source`` for frame ``i``, the path to name in messages)."""

    @property
    @abstractmethod
    def name(self) -> str:
        """A short name for the whole sequence (used in messages)."""

    # -- public -------------------------------------------------------------------------
    @property
    def fps(self) -> float:
        """Frames per second (frame k is at t = k / fps)."""
        return self._fps

    @fps.setter
    def fps(self, value: float) -> None:
        self._fps = check_fps(value, source=self.name)

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) in px of the first readable frame (decodes it on first use).

        Raises
        ------
        InputError
            No frame of the sequence can be read.
        """
        return self._reference()[0]

    @property
    def dtype(self) -> np.dtype[Any]:
        """Pixel type (``uint8`` or ``uint16``) of the first readable frame."""
        return self._reference()[1]

    #: The format's name (``coinvision info``'s ``format``).
    format_name = "frames"

    @property
    def timestamps(self) -> np.ndarray | None:
        """Per-frame times in s from the file's own clock, relative to frame 0; None if the
        file has none (then t = index / fps)."""
        return None

    @property
    def header_fps(self) -> float | None:
        """The frame rate the file's header states, 1/s; None if it states none."""
        return None

    @property
    def bit_depth(self) -> int:
        """Significant bits per sample: the header's for a camera file; 8 for ``uint8``
        images; for ``uint16`` images the smallest of 10, 12, 14, 16 bits that holds the first
        readable frame's maximum (a 12-bit camera's TIFFs hold 0..4095)."""
        self._reference()
        assert self._bits is not None
        return self._bits

    def time_of(self, i: int) -> float:
        """``Frame.t`` of frame ``i``, s (see :attr:`timestamps`, :attr:`use_timestamps`)."""
        ts = self.timestamps if self.use_timestamps else None
        return float(ts[i]) if ts is not None else i / self._fps

    def info(self) -> dict[str, Any]:
        """What the sequence holds, without analysing it (``coinvision info``; the fields are
        documented in docs/file-formats.md)."""
        height, width = self.shape
        ts = self.timestamps
        rate_ts = timestamp_rate(ts) if ts is not None else None
        n = len(self)
        if ts is not None and n > 1:
            duration = float(ts[-1] - ts[0]) + (1.0 / rate_ts if rate_ts else 0.0)
        else:
            duration = n / (self.header_fps or self._fps)
        return {"format": self.format_name, "path": self.name, "frames": n, "width": int(width),
                "height": int(height), "dtype": str(self.dtype), "bit_depth": self.bit_depth,
                "frame_rate_header": self.header_fps, "frame_rate_timestamps": rate_ts,
                "duration_s": duration, "gaps": timestamp_gaps(ts) if ts is not None else None,
                "exposure_s": None, "model": None}

    def get_frame(self, i: int) -> Frame:
        """Decode frame ``i`` (negative indices count from the end).

        Returns
        -------
        Frame
            With ``image=None`` and ``error`` set if the frame cannot be read (a warning
            naming the file is logged the first time).

        Raises
        ------
        IndexError
            ``i`` is out of range.
        InputError
            The frame's size or pixel type differs from the first readable frame's.
        """
        i = self._index(i)
        image, error = self._read(i)
        return self._frame(i, image, error)

    def __getitem__(self, i: int) -> Frame:
        return self.get_frame(i)

    def __iter__(self) -> Iterator[Frame]:
        """The frames in order, decoded one at a time."""
        for i in range(len(self)):
            yield self.get_frame(i)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, frames={len(self)}, fps={self._fps:g})"

    # -- internals ----------------------------------------------------------------------
    def _index(self, i: int) -> int:
        i = operator.index(i)
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"{self.name}: frame {i} out of range (0..{n - 1})")
        return i

    def _frame(self, i: int, image: np.ndarray | None, error: str | None) -> Frame:
        source, path = self._describe(i)
        if image is None:
            if error is None:
                error = "cannot be decoded"
            if i not in self._warned:
                self._warned.add(i)
                logger.warning("%s: unreadable frame %d skipped: %s", path, i, error)
        else:
            error = None
            self._check_like_reference(i, image, path)
        return Frame(index=i, t=self.time_of(i), image=image, source=source, error=error,
                     bit_depth=self._bits)

    def _check_like_reference(self, i: int, image: np.ndarray, path: str) -> None:
        if self._ref is None:
            self._reference(upto=(i, image))
        assert self._ref is not None
        shape, dtype, ref_source = self._ref
        if image.shape != shape:
            raise InputError(
                f"{path}: frame is {image.shape[1]}x{image.shape[0]} px but the first "
                f"readable frame ({ref_source}) is {shape[1]}x{shape[0]} px")
        if image.dtype != dtype:
            raise InputError(f"{path}: frame is {image.dtype} but the first readable frame "
                             f"({ref_source}) is {dtype}")

    def _set_reference(self, j: int, image: np.ndarray) -> None:
        self._ref = (image.shape[:2], image.dtype, self._describe(j)[0])
        if self._bits is None:  # a camera file's header sets it; images: from the first frame
            self._bits = 8 if image.dtype == np.uint8 else bits_for(int(image.max()))

    def _reference(
        self, upto: tuple[int, np.ndarray] | None = None,
    ) -> tuple[tuple[int, int], np.dtype[Any], str]:
        """Find (and cache) the first readable frame's shape, dtype and source.

        ``upto`` = (i, image) is an already decoded readable frame i: the scan stops there.
        """
        if self._ref is not None:
            return self._ref
        stop = upto[0] if upto is not None else len(self)
        for j in range(stop):
            image, error = self._read(j)
            if image is not None:
                self._set_reference(j, image)
                return self._ref  # type: ignore[return-value]
            self._frame(j, None, error)  # logs the warning once
        if upto is not None:
            self._set_reference(*upto)
            return self._ref  # type: ignore[return-value]
        raise InputError(f"{self.name}: none of the {len(self)} frames can be read")


class ImageFiles(FrameSequence):
    """Frames from an explicit list of image files, in the order given.

    Parameters
    ----------
    files : sequence of path
        The frames' files (PNG, JPEG, TIFF incl. 16-bit, BMP). Frame i is ``files[i]``.
    fps : float
        Frames per second (keyword-only; default 600).
    name : str, optional
        Name of the sequence for messages (default: the first file's folder).
    """

    format_name = "images"

    def __init__(self, files: Sequence[str | os.PathLike[str]], *, fps: float = DEFAULT_FPS,
                 name: str | None = None) -> None:
        paths = tuple(Path(f) for f in files)
        self._setup([str(p) for p in paths], [p.name for p in paths], name=name, fps=fps)
        self._files: tuple[Path, ...] | None = paths

    def _setup(self, paths: list[str], names: list[str], *, name: str | None,
               fps: float) -> None:
        # per-frame strings worked out once: the reader should add almost nothing to decode
        self._paths = paths
        self._names = names
        self._jpeg = [_suffix(n).lower() in _JPEG_SUFFIXES for n in names]
        self._files = None
        #: Frame-size limit, px: a frame whose header claims more is unreadable (not decoded).
        self.max_pixels = MAX_FRAME_PIXELS
        self._name = name if name is not None else (
            os.path.dirname(paths[0]) or "." if paths else "<no files>")
        FrameSequence.__init__(self, fps=fps)

    @property
    def files(self) -> tuple[Path, ...]:
        """The frames' files, in frame order (made on first use)."""
        if self._files is None:
            self._files = tuple(Path(p) for p in self._paths)
        return self._files

    @property
    def name(self) -> str:
        return self._name

    def __len__(self) -> int:
        return len(self._paths)

    def _describe(self, i: int) -> tuple[str, str]:
        return self._names[i], self._paths[i]

    def _read(self, i: int) -> tuple[np.ndarray | None, str | None]:
        path = self._paths[i]
        refused = check_image_header(path, max_pixels=self.max_pixels)
        if refused is not None:
            return None, refused
        image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if image is None:
            return None, _why_unreadable(Path(path))
        if self._jpeg[i] and not _jpeg_complete(path):
            # libjpeg pads a truncated JPEG with grey and returns it: reject it here.
            return None, "truncated JPEG (no end-of-image marker)"
        return (image if image.ndim == 2 and image.dtype in _DTYPES
                else to_grey(image, source=path)), None


class ImageFolder(ImageFiles):
    """Frames from the image files directly in a directory, in natural order.

    Only files with an image suffix (``IMAGE_SUFFIXES``, any case) count; hidden files and
    subfolders are ignored. The listing is taken once, at construction (one ``os.scandir``),
    unless ``names`` gives it: the image file names in the directory, in natural order, as
    :func:`image_names` returns them (``open_toss`` lists the folder once for its checks and
    passes them on; they are not checked again).

    Raises
    ------
    InputError
        ``directory`` is not a directory, or holds no image files.
    """

    def __init__(self, directory: str | os.PathLike[str], *, fps: float = DEFAULT_FPS,
                 names: Sequence[str] | None = None) -> None:
        self.directory = Path(directory)
        if names is None:
            if not self.directory.is_dir():
                raise InputError(f"{self.directory}: not a directory")
            try:
                names = image_names(self.directory)
            except OSError as exc:
                raise InputError(f"{self.directory}: cannot list directory: "
                                 f"{exc.strerror or exc}") from None
        if not names:
            raise InputError(f"{self.directory}: no image files "
                             f"({', '.join(sorted(IMAGE_SUFFIXES))}) in this directory")
        base = str(self.directory)
        # str(Path(base) / n), without a Path per file
        lead = "" if base == "." else (base if base.endswith(os.sep) else base + os.sep)
        self._setup([lead + n for n in names], list(names), name=base, fps=fps)


class PrefixGroup(ImageFiles):
    """The frames of one toss in a flat directory, chosen by file-name prefix.

    Parameters
    ----------
    files : sequence of path
        The group's files; they are put in natural order.
    prefix : str
        The toss prefix shared by the files (``toss27`` for ``toss27_0001.png``).
    fps : float
        Frames per second (keyword-only; default 600).
    """

    def __init__(self, files: Sequence[str | os.PathLike[str]], prefix: str, *,
                 fps: float = DEFAULT_FPS) -> None:
        self.prefix = prefix
        ordered = natural_sorted(files)
        if not ordered:
            raise InputError(f"{prefix}: no image files in the group")
        super().__init__(ordered, fps=fps, name=str(ordered[0].parent / f"{prefix}*"))


class VideoFile(FrameSequence):
    """Frames decoded from a video file (mp4, avi, mov) through ``cv2.VideoCapture``.

    Reading in order decodes each frame once, without seeking; a jump forward of up to 32
    frames grabs through, any other jump seeks (and verifies the position, reopening the file
    and grabbing forward if the container cannot seek exactly). The most recently decoded frame
    is cached. The capture is closed by :meth:`close` (or ``with``), reopened when needed, and
    dropped when the object is pickled.

    Parameters
    ----------
    path : path
        The video file.
    fps : float, optional
        Frames per second; None (default) uses the video's metadata (``metadata_fps``), or 600
        if it has none, and each frame's ``t`` is its presentation time in the container (a
        variable-frame-rate video keeps its real times). Given: t = index / fps.

    Attributes
    ----------
    metadata_fps : float or None
        The frame rate stored in the file, None if absent or not positive.

    Raises
    ------
    InputError
        The file cannot be opened as a video or holds no frames.
    """

    def __init__(self, path: str | os.PathLike[str], *, fps: float | None = None) -> None:
        self.path = Path(path)
        self._cap: Any = None
        self._next = 0  # index of the frame the capture will decode next
        self._last: tuple[int, np.ndarray | None, str | None] | None = None
        self._pts: dict[int, float] = {}  # presentation time (s) of each frame decoded so far
        self._all_pts: np.ndarray | None = None
        cap = self._open()
        meta_fps = float(cap.get(cv2.CAP_PROP_FPS))
        self.metadata_fps: float | None = (
            meta_fps if math.isfinite(meta_fps) and meta_fps > 0 else None)
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        if math.isfinite(count) and 0 < count < 2**31:
            self._n = round(count)
        else:
            self._n = self._count_frames()
        if self._n <= 0:
            self.close()
            raise InputError(f"{self.path}: the video holds no frames")
        super().__init__(fps=fps if fps is not None else (self.metadata_fps or DEFAULT_FPS))
        # a rate given by the caller overrides the container's times (a high-speed camera's
        # export often carries a playback rate): then t = index / fps
        self.use_timestamps = fps is None

    format_name = "video"

    @property
    def name(self) -> str:
        return str(self.path)

    def __len__(self) -> int:
        return self._n

    @property
    def header_fps(self) -> float | None:
        return self.metadata_fps

    @property
    def timestamps(self) -> np.ndarray | None:
        """The presentation times (s) of all frames, once :meth:`scan_timestamps` has run
        (None before). Without a scan, each frame's ``t`` is still its own presentation time,
        read as it is decoded (a variable-frame-rate phone video keeps its real times)."""
        return self._all_pts

    def scan_timestamps(self) -> np.ndarray:
        """Grab through the whole video once and return every frame's presentation time, s
        (FFmpeg's, via ``CAP_PROP_POS_MSEC``). Costs one decode pass."""
        if self._all_pts is None:
            self.close()
            cap = self._capture()
            out = []
            while len(out) < self._n and cap.grab():
                out.append(float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0)
                self._next += 1
            self.close()
            self._all_pts = np.asarray(out, dtype=float) if len(out) == self._n else None
        return self._all_pts if self._all_pts is not None else np.arange(self._n) / self._fps

    def time_of(self, i: int) -> float:
        if self.use_timestamps:
            if self._all_pts is not None:
                return float(self._all_pts[i])
            pts = self._pts.get(i)
            if pts is not None:
                return pts
        return i / self._fps

    def _describe(self, i: int) -> tuple[str, str]:
        return f"{self.path.name}#{i}", f"{self.path} frame {i}"

    def close(self) -> None:
        """Release the capture (it is reopened if frames are read again)."""
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._next = 0

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.update(_cap=None, _next=0, _last=None)
        return state

    def _open(self) -> Any:
        api = cv2.CAP_FFMPEG if cv2.videoio_registry.hasBackend(cv2.CAP_FFMPEG) else cv2.CAP_ANY
        cap = cv2.VideoCapture(str(self.path), api)
        if not cap.isOpened():
            cap.release()
            raise InputError(f"{self.path}: cannot open the video (not a video OpenCV can "
                             "decode, or truncated)")
        self._cap = cap
        self._next = 0
        return cap

    def _capture(self) -> Any:
        return self._cap if self._cap is not None else self._open()

    def _count_frames(self) -> int:
        """Count frames by grabbing through the file (when the container does not say)."""
        logger.info("%s: frame count not in the metadata; counting frames", self.path)
        cap = self._capture()
        n = 0
        while cap.grab():
            n += 1
        self.close()
        return n

    def _seek(self, i: int) -> None:
        cap = self._capture()
        if 0 <= self._next < i <= self._next + _GRAB_AHEAD:
            while self._next < i and cap.grab():
                self._next += 1
            return
        if cap.set(cv2.CAP_PROP_POS_FRAMES, i) and int(cap.get(cv2.CAP_PROP_POS_FRAMES)) == i:
            self._next = i
            return
        logger.debug("%s: inexact seek to frame %d; reading forward from the start",
                     self.path, i)
        self.close()
        cap = self._open()
        while self._next < i and cap.grab():
            self._next += 1

    def _read(self, i: int) -> tuple[np.ndarray | None, str | None]:
        if self._last is not None and self._last[0] == i:
            return self._last[1], self._last[2]
        if self._next != i or self._cap is None:
            self._seek(i)
        image: np.ndarray | None = None
        error: str | None = None
        if self._next != i:
            error = "beyond the end of the stream"
        else:
            ok, raw = self._cap.read()
            self._next = i + 1
            pts = float(self._cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
            if ok and math.isfinite(pts) and pts >= 0:
                self._pts[i] = pts
            if ok and raw is not None:
                image = to_grey(raw, source=f"{self.path} frame {i}")
            else:
                error = "cannot be decoded (corrupt or beyond the end of the stream)"
                self._next = -1  # position unknown: seek next time
        self._last = (i, image, error)
        return image, error


def _why_unreadable(path: Path) -> str:
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return "file not found"
    except OSError as exc:
        return f"cannot access: {exc.strerror or exc}"
    if size == 0:
        return "empty file (0 bytes)"
    if not os.access(path, os.R_OK):
        return "permission denied"
    return f"cannot be decoded (truncated or corrupt, {size} bytes)"


def _jpeg_complete(path: str) -> bool:
    """True if a JPEG file ends with its end-of-image marker (FF D9) in its last bytes."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - _JPEG_TAIL))
            return b"\xff\xd9" in fh.read()
    except OSError:
        return False


#: Bit depths a 16-bit image is taken to carry, smallest first (cameras write 10, 12, 14).
_BIT_DEPTHS = (10, 12, 14, 16)


def bits_for(max_value: int) -> int:
    """The smallest of 8 (for max ≤ 255 in an 8-bit image only), 10, 12, 14, 16 bits whose
    range 0 .. 2**bits − 1 holds ``max_value`` (a 16-bit image's real range)."""
    for b in _BIT_DEPTHS:
        if max_value < (1 << b):
            return b
    return 16


def timestamp_rate(ts: np.ndarray | None) -> float | None:
    """Frame rate measured from per-frame times (s): 1 / the median interval; None for fewer
    than two frames or non-increasing times. The median ignores gaps (dropped frames)."""
    if ts is None or len(ts) < 2:
        return None
    d = np.diff(np.asarray(ts, dtype=float))
    med = float(np.median(d))
    return 1.0 / med if med > 0 and math.isfinite(med) else None


def timestamp_gaps(ts: np.ndarray | None, *, factor: float = 1.5) -> int:
    """How many intervals between consecutive frames exceed ``factor`` × the median interval
    (dropped or skipped frames, kept as gaps in t)."""
    if ts is None or len(ts) < 3:
        return 0
    d = np.diff(np.asarray(ts, dtype=float))
    return int(np.count_nonzero(d > factor * float(np.median(d))))

"""A toss: its frames, its ``toss.json`` and its frame rate; finding the tosses under a root.

A toss is (GUIDE §8)

- a **directory of frames** (PNG, JPEG, TIFF incl. 16-bit, BMP, natural order); its metadata
  is ``toss.json`` in that directory; its name is the directory's name;
- a **video file** (``.mp4``, ``.avi``, ``.mov``); its metadata is ``toss.json`` in the video's
  folder, overridden key by key by ``<video stem>.toss.json`` there if present (so a folder of
  videos can share one ``toss.json`` and each video refine it); its name is the video's stem;
- a **prefix group**: the frames in a flat directory whose file names carry the same toss
  prefix (``toss27_0001.png``, ``toss27-0001.png`` → ``toss27``); its metadata is the
  directory's ``toss.json`` overridden by ``<prefix>.toss.json``; its name is the prefix.

Frame rate precedence: the ``fps`` argument (the ``--fps`` option) > ``toss.json`` > the
video's metadata > 600 fps with a warning. Nothing here writes anything, least of all into
the input.

Finding and classifying tosses (:func:`find_tosses`, :func:`source_for`) needs only the
standard library (:mod:`coinvision.ingest.listing`); OpenCV and numpy are imported when a
toss is opened (:func:`open_toss`).
"""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from coinvision.errors import InputError
from coinvision.ingest.listing import (
    IMAGE_SUFFIXES,
    VIDEO_SUFFIXES,
    _suffix,
    count_images,
    image_names,
    is_image_file,
    is_video_file,
    natural_key,
)
from coinvision.ingest.metadata import TOSS_JSON, TossMeta

if TYPE_CHECKING:
    from coinvision.ingest.frames import FrameSequence

logger = logging.getLogger(__name__)

TossKind = Literal["folder", "video", "prefix"]
FpsSource = Literal["option", "toss.json", "video", "default"]

#: Subfolder names that :func:`find_tosses` never treats as tosses (the default output place).
IGNORED_DIRS = frozenset({"coinvision-out"})

#: A frame rate from video metadata below this (fps) gets a warning (likely a playback rate).
LOW_VIDEO_FPS = 100.0

# "<prefix><_ or -><digits>" at the end of a file stem; the prefix is everything before the
# last separator followed by digits only.
_PREFIX = re.compile(r"^(?P<prefix>.+)[_-](?P<number>\d+)$")


@dataclass(frozen=True)
class TossSource:
    """Where one toss's frames are, as found by :func:`find_tosses` (or built by hand).

    Parameters
    ----------
    name : str
        The toss's name (output folder name, ``toss`` column).
    path : Path
        The frames' directory (``folder``, ``prefix``) or the video file (``video``).
    kind : {"folder", "video", "prefix"}
        A directory of frames, a video file, or a prefix group in a flat directory.
    files : tuple of Path
        The group's image files, in natural order (``prefix`` only; empty otherwise).
    prefix : str
        The shared file-name prefix (``prefix`` only; ``""`` otherwise).
    """

    name: str
    path: Path
    kind: TossKind
    files: tuple[Path, ...] = ()
    prefix: str = ""

    @property
    def metadata_paths(self) -> tuple[Path, ...]:
        """The ``toss.json`` files read for this toss, later ones overriding earlier ones."""
        if self.kind == "folder":
            return (self.path / TOSS_JSON,)
        if self.kind == "video":
            return (self.path.parent / TOSS_JSON,
                    self.path.parent / f"{self.path.stem}.{TOSS_JSON}")
        folder = self.path
        own = (folder / f"{self.prefix}.{TOSS_JSON}",) if self.prefix else ()
        return (folder / TOSS_JSON, *own)


@dataclass
class Toss:
    """An opened toss: lazy frames plus what is known about the recording.

    Parameters
    ----------
    name : str
        The directory's name, the video's stem, or the prefix.
    source : Path
        The frames' directory or the video file (for a prefix group: its directory).
    frames : FrameSequence
        The frames, read lazily; ``frames.fps == fps``.
    meta : TossMeta
        The merged ``toss.json`` contents (defaults where absent).
    fps : float
        Frames per second used for t = index / fps.
    fps_source : {"option", "toss.json", "video", "default"}
        Where ``fps`` came from.
    warnings : list of str
        Warnings for the report (each is also logged once when the toss is opened).
    """

    name: str
    source: Path
    frames: FrameSequence
    meta: TossMeta
    fps: float
    fps_source: FpsSource
    warnings: list[str] = field(default_factory=list)


def toss_prefix(filename: str | os.PathLike[str]) -> str | None:
    """The toss prefix of an image file name: ``toss27_0001.png`` → ``toss27``; else None."""
    name = filename if isinstance(filename, str) and "/" not in filename else Path(filename).name
    suffix = _suffix(name)
    m = _PREFIX.match(name[:-len(suffix)] if suffix else name)  # Path(name).stem
    return m.group("prefix") if m else None


def split_by_prefix(files: Iterable[str | os.PathLike[str]]) -> dict[str, list[Path]]:
    """Group image files by :func:`toss_prefix`, in natural order of prefix and of file.

    Files without a prefix are grouped under ``""``.
    """
    groups: dict[str, list[Path]] = {}
    for f in files:
        p = Path(f)
        groups.setdefault(toss_prefix(p.name) or "", []).append(p)
    return {k: sorted(v, key=lambda p: natural_key(p.name))
            for k, v in sorted(groups.items(), key=lambda kv: natural_key(kv[0]))}


def source_for(path: str | os.PathLike[str]) -> TossSource:
    """Classify a path given as a toss (a directory of frames or a video file).

    Raises
    ------
    InputError
        The path does not exist, is an image or another unsupported file type, or is a
        directory without images.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file or directory")
    if p.is_dir():
        _check_toss_dir(p)
        return TossSource(name=_dir_name(p), path=p, kind="folder")
    if is_video_file(p.name):
        return TossSource(name=p.stem, path=p, kind="video")
    if is_image_file(p.name):
        raise InputError(f"{p}: a single image is not a toss; pass the directory of frames "
                         f"({p.parent})")
    suffixes = ", ".join(sorted(VIDEO_SUFFIXES))
    raise InputError(f"{p}: unsupported file type {p.suffix or '(no suffix)'!r} (a toss is a "
                     f"directory of frames or a video: {suffixes})")


def open_toss(path: str | os.PathLike[str] | TossSource, *, fps: float | None = None) -> Toss:
    """Open a toss lazily: a directory of frames, a video file, or a :class:`TossSource`.

    Parameters
    ----------
    path : path or TossSource
        The toss.
    fps : float, optional
        Frames per second (the ``--fps`` option); overrides ``toss.json`` and the video.

    Returns
    -------
    Toss
        Nothing is decoded for a frame folder; a video is opened (its header read).

    Raises
    ------
    InputError
        One line naming the path: it does not exist; a directory with no images (or with
        frames of several tosses by prefix); an unsupported file type; a video that cannot be
        opened; ``fps`` ≤ 0 or not finite; an invalid ``toss.json``.
    """
    from coinvision.ingest.frames import (
        DEFAULT_FPS,
        ImageFolder,
        PrefixGroup,
        VideoFile,
        check_fps,
    )

    names: list[str] | None = None
    if isinstance(path, TossSource):
        src = path
        if src.kind == "folder" and src.path.is_dir():
            names = _check_toss_dir(src.path)  # as source_for does for a path
    else:
        src = source_for(path)
    if fps is not None:
        fps = check_fps(fps, source=str(src.path), what="--fps")
    meta = _read_meta(src.metadata_paths)
    frames: FrameSequence
    if src.kind == "video":
        if not src.path.is_file():
            raise InputError(f"{src.path}: no such file")
        frames = VideoFile(src.path)
        video_fps = frames.metadata_fps
    elif src.kind == "prefix":
        frames = PrefixGroup(src.files, src.prefix)
        video_fps = None
    else:
        frames = ImageFolder(src.path, names=names if names is not None
                             else _check_toss_dir(src.path))
        video_fps = None
    warnings: list[str] = []
    fps_source: FpsSource
    if fps is not None:
        fps_source = "option"
    elif meta.fps is not None:
        fps, fps_source = meta.fps, "toss.json"
    elif video_fps is not None:
        fps, fps_source = video_fps, "video"
        if fps < LOW_VIDEO_FPS:
            warnings.append(f"{src.path}: frame rate {fps:g} fps from the video's metadata; "
                            "high-speed cameras often store a playback rate there: set fps "
                            "in toss.json or --fps if the capture rate differs")
    else:
        fps, fps_source = DEFAULT_FPS, "default"
        where = "no --fps, no fps in toss.json" + (
            ", none in the video's metadata" if src.kind == "video" else "")
        warnings.append(f"{src.path}: frame rate unknown ({where}): assuming {DEFAULT_FPS:g} "
                        "fps; times and spin rates scale with it")
    frames.fps = fps
    for w in warnings:
        logger.warning("%s", w)
    logger.debug("%s: %d frames, %g fps (%s)", src.path, len(frames), fps, fps_source)
    return Toss(name=src.name, source=src.path, frames=frames, meta=meta, fps=fps,
                fps_source=fps_source, warnings=warnings)


def find_tosses(root: str | os.PathLike[str]) -> list[TossSource]:
    """The tosses directly under ``root`` (for ``coinvision batch``), in a deterministic order.

    - each subfolder with image files directly in it is one toss (``folder``; not recursive;
      hidden folders and ``coinvision-out`` are skipped);
    - each video file in ``root`` is one toss (``video``);
    - image files in ``root`` itself are split by :func:`toss_prefix` into ``prefix`` tosses;
      images without a prefix form one group named after ``root``.

    Order: subfolders, then videos, then prefix groups, each in natural order. Names are made
    unique: a video whose stem is already taken is named by its file name
    (``toss27.mp4``), a prefix group by ``<prefix>_frames`` (then ``~2``, ``~3``, ...).

    Raises
    ------
    InputError
        ``root`` does not exist or is not a directory.
    """
    root = Path(root)
    if not root.exists():
        raise InputError(f"{root}: no such file or directory")
    if not root.is_dir():
        raise InputError(f"{root}: not a directory (batch takes a directory of tosses)")
    try:
        with os.scandir(root) as it:
            entries = sorted(it, key=lambda e: natural_key(e.name))
    except OSError as exc:
        raise InputError(f"{root}: cannot list directory: {exc.strerror or exc}") from None
    taken: set[str] = set()
    found: list[TossSource] = []

    def unique(name: str, alternative: str) -> str:
        for candidate in (name, alternative):
            if candidate not in taken:
                break
        else:
            k = 2
            while f"{alternative}~{k}" in taken:
                k += 1
            candidate = f"{alternative}~{k}"
        taken.add(candidate)
        return candidate

    for e in entries:
        if e.name.startswith(".") or e.name in IGNORED_DIRS or not e.is_dir():
            continue
        try:
            has_images = count_images(e.path, stop_at=1) > 0
        except OSError as exc:
            logger.warning("%s: cannot list directory, skipped: %s", e.path,
                           exc.strerror or exc)
            continue
        if has_images:
            found.append(TossSource(name=unique(e.name, e.name), path=Path(e.path),
                                    kind="folder"))
    for e in entries:
        if is_video_file(e.name) and e.is_file():
            found.append(TossSource(name=unique(Path(e.name).stem, e.name), path=Path(e.path),
                                    kind="video"))
    images = [e.path for e in entries if is_image_file(e.name) and e.is_file()]
    for prefix, files in split_by_prefix(images).items():
        name = prefix or _dir_name(root)
        found.append(TossSource(name=unique(name, f"{name}_frames"), path=root, kind="prefix",
                                files=tuple(files), prefix=prefix))
    return found


# -- internals ---------------------------------------------------------------------------


def _dir_name(p: Path) -> str:
    return p.resolve().name or str(p)


def _check_toss_dir(p: Path) -> list[str]:
    """The image names in directory ``p`` (natural order), if it is one toss's frames;
    else InputError saying what it holds. One ``os.scandir`` when it is a toss."""
    try:
        images = image_names(p)
    except OSError as exc:
        raise InputError(f"{p}: cannot list directory: {exc.strerror or exc}") from None
    if not images:
        try:
            entries = sorted(os.listdir(p), key=natural_key)
        except OSError as exc:
            raise InputError(f"{p}: cannot list directory: {exc.strerror or exc}") from None
        hint = ""
        videos = [n for n in entries if is_video_file(n)]
        subdirs = [n for n in entries if (p / n).is_dir() and not n.startswith(".")]
        if videos:
            hint = f"; it holds video {videos[0]!r}: pass the video file"
        elif subdirs and any(_has_images(p / d) for d in subdirs):
            hint = "; its subfolders hold frames: use 'coinvision batch' for a folder of tosses"
        raise InputError(f"{p}: no image files ({', '.join(sorted(IMAGE_SUFFIXES))}) in this "
                         f"directory{hint}")
    prefixes = sorted({k for n in images if (k := toss_prefix(n))}, key=natural_key)
    if len(prefixes) > 1:
        shown = ", ".join(prefixes[:3]) + (", ..." if len(prefixes) > 3 else "")
        raise InputError(f"{p}: holds the frames of {len(prefixes)} tosses by file-name prefix "
                         f"({shown}); use 'coinvision batch' to split them")
    return images


def _has_images(p: Path) -> bool:
    try:
        return count_images(p, stop_at=1) > 0
    except OSError:
        return False


def _read_json(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: cannot read toss metadata: {exc}") from None
    TossMeta.from_dict(d, source=str(path))  # validates; the error names this file
    if isinstance(d, dict) and isinstance(d.get("calibration"), str):  # relative to this file
        d = {**d, "calibration": str(path.parent / d["calibration"])}
    return d


def _read_meta(paths: Iterable[Path]) -> TossMeta:
    """Merge the ``toss.json`` files (later ones override earlier ones key by key)."""
    merged: dict[str, Any] = {}
    read: list[str] = []
    for p in paths:
        d = _read_json(p)
        if d is not None:
            merged.update(d)
            read.append(str(p))
    return TossMeta.from_dict(merged, source=" + ".join(read) or TOSS_JSON)


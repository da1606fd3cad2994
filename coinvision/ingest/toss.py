"""A toss: its frames, its ``toss.json`` and its frame rate; finding the tosses under a root.

A toss is (docs/contract.md)

- a **directory of frames** (PNG, JPEG, TIFF incl. 16-bit, BMP, natural order); its metadata
  is ``toss.json`` in that directory; its name is the directory's name;
- a **video file** (``.mp4``, ``.avi``, ``.mov``) or a **camera file** (Phantom ``.cine``,
  Photron ``.mraw`` with its ``.cihx``/``.cih`` beside it, NorPix ``.seq``; the readers come
  from the registry :mod:`coinvision.ingest.readers`); its metadata is ``toss.json`` in the video's
  folder, overridden key by key by ``<video stem>.toss.json`` there if present (so a folder of
  videos can share one ``toss.json`` and each video refine it); its name is the video's stem;
- a **folder holding exactly one video or camera file** (and no images), with its
  ``toss.json``: the toss is that file; its name is the folder's name;
- a **prefix group**: the frames in a flat directory whose file names carry the same toss
  prefix (``toss27_0001.png``, ``toss27-0001.png`` → ``toss27``); its metadata is the
  directory's ``toss.json`` overridden by ``<prefix>.toss.json``; its name is the prefix.

Frame rate precedence: the ``fps`` argument (the ``--fps`` option) > ``toss.json`` > the
rate measured from the file's per-frame timestamps > the rate its header states (a video's
metadata) > 600 fps with a warning. Time: a camera file with per-frame timestamps (CINE's time
block, SEQ's) gives each frame the camera's own time, whatever the rate (a rate that disagrees
with the timestamps is a warning stating both); a video gives each frame its presentation time
unless the rate was given (``--fps`` or ``toss.json``: then t = index / fps, as a high-speed
camera's video export usually carries a playback rate); else t = index / fps.

Nothing here writes anything, least of all into the input.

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
from coinvision.ingest.listing import (  # noqa: F401  (VIDEO_SUFFIXES, is_video_file: kept)
    FILE_TOSS_SUFFIXES,
    IMAGE_SUFFIXES,
    VIDEO_SUFFIXES,
    _suffix,
    count_images,
    image_names,
    is_image_file,
    is_toss_file,
    is_video_file,
    natural_key,
)
from coinvision.ingest.metadata import TOSS_JSON, TossMeta

if TYPE_CHECKING:
    from coinvision.ingest.frames import FrameSequence

logger = logging.getLogger(__name__)

TossKind = Literal["folder", "video", "prefix"]
FpsSource = Literal["option", "toss.json", "timestamps", "header", "video", "default"]

#: Subfolder names that :func:`find_tosses` never treats as tosses (the default output place).
IGNORED_DIRS = frozenset({"coinvision-out"})

#: A frame rate from video metadata below this (fps) gets a warning (likely a playback rate).
LOW_VIDEO_FPS = 100.0

#: Two frame rates (header, timestamps, toss.json) that differ by more than this fraction are
#: reported as disagreeing.
RATE_TOLERANCE = 0.01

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
        A directory of frames, a single file (a video or a camera file), or a prefix group in
        a flat directory.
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
        Frames per second (t = index / fps where the file has no per-frame timestamps).
    fps_source : {"option", "toss.json", "timestamps", "header", "video", "default"}
        Where ``fps`` came from (``timestamps``: measured from a camera file's per-frame
        times; ``header``: a camera file's header; ``video``: a video's metadata).
    warnings : list of str
        Warnings for the report (each is also logged once when the toss is opened).
    camera_file : dict or None
        For a camera or video file: summary.json's ``camera_file`` (``format``,
        ``bit_depth``, ``frame_rate_header``, ``frame_rate_timestamps``, ``exposure_s``,
        ``model``; null where the header says nothing); None for image frames.
    """

    name: str
    source: Path
    frames: FrameSequence
    meta: TossMeta
    fps: float
    fps_source: FpsSource
    warnings: list[str] = field(default_factory=list)
    camera_file: dict[str, Any] | None = None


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
        single = _single_toss_file(p)
        if single is not None:
            return TossSource(name=_dir_name(p), path=single, kind="video")
        _check_toss_dir(p)
        return TossSource(name=_dir_name(p), path=p, kind="folder")
    if is_toss_file(p.name):
        return TossSource(name=p.stem, path=p, kind="video")
    if p.suffix.lower() in (".cihx", ".cih"):  # a Photron header: the toss is its .mraw
        mraw = next((m for m in (p.with_suffix(".mraw"), p.with_suffix(".MRAW")) if m.is_file()),
                    None)
        if mraw is None:
            raise InputError(f"{p}: a Photron header without its .mraw beside it (no frames)")
        return TossSource(name=p.stem, path=mraw, kind="video")
    if is_image_file(p.name):
        raise InputError(f"{p}: a single image is not a toss; pass the directory of frames "
                         f"({p.parent})")
    suffixes = ", ".join(sorted(FILE_TOSS_SUFFIXES))
    raise InputError(f"{p}: unsupported file type {p.suffix or '(no suffix)'!r} (a toss is a "
                     f"directory of frames, a video or a camera file: {suffixes})")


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
        check_fps,
        timestamp_gaps,
        timestamp_rate,
    )
    from coinvision.ingest.readers import open_file, spec_for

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
    camera = False
    if src.kind == "video":
        if not src.path.is_file():
            raise InputError(f"{src.path}: no such file")
        frames = open_file(src.path)
        spec = spec_for(src.path)
        camera = spec is not None and spec.kind == "camera"
        header_fps = frames.header_fps
    elif src.kind == "prefix":
        frames = PrefixGroup(src.files, src.prefix)
        header_fps = None
    else:
        frames = ImageFolder(src.path, names=names if names is not None
                             else _check_toss_dir(src.path))
        header_fps = None
    ts = frames.timestamps
    ts_fps = timestamp_rate(ts)
    warnings: list[str] = []
    fps_source: FpsSource
    if fps is not None:
        fps_source = "option"
    elif meta.fps is not None:
        fps, fps_source = meta.fps, "toss.json"
    elif ts_fps is not None:
        fps, fps_source = ts_fps, "timestamps"
    elif header_fps is not None:
        fps, fps_source = header_fps, "header" if camera else "video"
        if fps < LOW_VIDEO_FPS and not camera:
            warnings.append(f"{src.path}: frame rate {fps:g} fps from the video's metadata; "
                            "high-speed cameras often store a playback rate there: set fps "
                            "in toss.json or --fps if the capture rate differs")
    else:
        fps, fps_source = DEFAULT_FPS, "default"
        where = "no --fps, no fps in toss.json" + (
            ", none in the file's header" if src.kind == "video" else "")
        warnings.append(f"{src.path}: frame rate unknown ({where}): assuming {DEFAULT_FPS:g} "
                        "fps; times and spin rates scale with it")
    frames.fps = fps
    if src.kind == "video" and not camera and fps_source in ("option", "toss.json"):
        frames.use_timestamps = False  # the given rate overrides the container's times
    if ts_fps is not None:
        if header_fps is not None and not _rates_agree(header_fps, ts_fps):
            warnings.append(f"{src.path}: the header says {header_fps:g} fps but the frames' "
                            f"timestamps are {ts_fps:.6g} fps apart (the camera may have "
                            "saved every n-th frame): t from the timestamps")
        if fps_source in ("option", "toss.json") and not _rates_agree(fps, ts_fps):
            warnings.append(f"{src.path}: fps {fps:g} ({fps_source}) disagrees with the "
                            f"frames' timestamps ({ts_fps:.6g} fps): t from the timestamps")
        gaps = timestamp_gaps(ts)
        if gaps:
            warnings.append(f"{src.path}: {gaps} gap(s) in the frames' timestamps (dropped or "
                            "skipped frames), kept as gaps in t")
    camera_file = None
    if src.kind == "video":
        info = frames.info()
        camera_file = {k: info.get(k) for k in ("format", "bit_depth", "frame_rate_header",
                                                 "frame_rate_timestamps", "exposure_s",
                                                 "model")}
    for w in warnings:
        logger.warning("%s", w)
    logger.debug("%s: %d frames, %g fps (%s)", src.path, len(frames), fps, fps_source)
    return Toss(name=src.name, source=src.path, frames=frames, meta=meta, fps=fps,
                fps_source=fps_source, warnings=warnings, camera_file=camera_file)


def find_tosses(root: str | os.PathLike[str]) -> list[TossSource]:
    """The tosses directly under ``root`` (for ``coinvision batch``), in a deterministic order.

    - each subfolder with image files directly in it is one toss (``folder``; not recursive;
      hidden folders and ``coinvision-out`` are skipped);
    - each subfolder without images holding exactly one video or camera file is one toss
      (``video``, named after the subfolder);
    - each video or camera file in ``root`` is one toss (``video``);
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
        else:
            single = _single_toss_file(Path(e.path))
            if single is not None:
                found.append(TossSource(name=unique(e.name, e.name), path=single,
                                        kind="video"))
    for e in entries:
        if is_toss_file(e.name) and e.is_file():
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


def _rates_agree(a: float, b: float) -> bool:
    return abs(a - b) <= RATE_TOLERANCE * max(abs(a), abs(b))


def _single_toss_file(p: Path) -> Path | None:
    """The one video or camera file in directory ``p`` if it holds no images and exactly one
    such file (a toss given as its folder); else None."""
    try:
        with os.scandir(p) as it:
            entries = [e for e in it if not e.name.startswith(".")]
    except OSError:
        return None
    if any(is_image_file(e.name) for e in entries):
        return None
    files = [e for e in entries if is_toss_file(e.name) and e.is_file()]
    return Path(files[0].path) if len(files) == 1 else None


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
        videos = [n for n in entries if is_toss_file(n)]
        subdirs = [n for n in entries if (p / n).is_dir() and not n.startswith(".")]
        if videos:
            hint = (f"; it holds {len(videos)} video or camera files ({videos[0]!r}, ...): "
                    "pass one of them, or use 'coinvision batch'")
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


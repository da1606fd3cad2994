"""Writing rendered footage to disk: a toss folder with ``toss.json`` and ``truth.json``.

I/O at the edge: :func:`coinvision.synth.render.render_toss` makes the frames and the truth in
memory; :func:`write_toss` writes them, every file atomically (coinvision.ioutil).

Layout
------
- ``png``: ``frame_0000.png``, ``frame_0001.png``, … (8-bit grey, or 16-bit if the frames
  are uint16);
- ``tiff16``: ``frame_0000.tiff``, … 16-bit grey (8-bit frames are scaled ×257);
- ``cine`` / ``mraw``: one camera file ``<name>.cine`` (Phantom, 12-bit packed) or
  ``<name>.mraw`` + ``<name>.cihx`` (Photron, 12-bit packed): the frames on a 12-bit scale,
  round(v · 4095 / 65535) of 16-bit frames (:mod:`coinvision.synth.camera_files`);
- ``mp4`` / ``avi``: one video ``<name>.mp4`` / ``<name>.avi`` (``name`` defaults to the
  folder's name). mp4 uses the ``mp4v`` codec (lossy: it smooths the noise, and read back
  through OpenCV the grey levels come out ~4 lower); avi uses ``FFV1`` (lossless; ``MJPG`` if
  FFV1 is unavailable). Videos are 8-bit, stored as BGR with equal channels.

Beside the frames: ``toss.json`` (what a person filming would record; docs/contract.md and
:mod:`coinvision.ingest.metadata`: ``fps``, ``coin_diameter_mm``, ``coin_thickness_mm``,
``coin_mass_g``, ``inner_disk_ratio``, ``focal_length_px`` — null for an orthographic camera —
and ``notes``) and ``truth.json`` (the renderer's truth; the pipeline never reads it).

truth.json
----------
Angles in rad, lengths in mm, image positions in px (docs/conventions.md §1: u right, v down, origin
at
the top-left pixel's centre); vectors in the camera frame (X = +u, Y = −v, Z toward the
viewer). Ellipses are objects ``{cx, cy, a, b, theta}`` with a ≥ b ≥ 0 and θ ∈ [0, π) the
major axis's angle from +u toward +v.

Top level:

``format``, ``version``
    ``"coinvision-truth"``, 1.
``seed``
    The seed the frames were drawn with.
``fps``, ``n_frames``, ``width``, ``height``
    Frame rate (1/s), number of frames, image size (px).
``coin``
    ``radius_mm``, ``thickness_mm``, ``mass_g``, ``i1_kg_m2``, ``i3_kg_m2`` (moments of
    inertia about a diameter and the axis) and ``inertia_factor`` (1 − I₁/I₃).
``motion``
    ``psi`` (ψ, the angle between the heads normal and M̂, in [0, π]), ``psi_folded``
    (min(ψ, π − ψ)), ``phi`` (φ = ∠(K, M̂)), ``m_hat`` (M̂), ``up`` (the lab's up K, as the
    camera roll turns it), ``omega_n_rad_s`` / ``omega_n_rev_s`` (ω_N), ``omega_pr_rad_s``
    (ω_pr = (1 − I₁/I₃)·ω_N·cos ψ), ``berry_phase_per_rev`` (ΔA = −2π(1 − I₁/I₃)·cos ψ),
    ``gravity_mm_s2`` (9810), ``t_apex`` (s from the release to the apex), ``clip_start``
    (flight time of frame 0, s), ``apex_mm`` (the centre at the apex, camera frame) and
    ``velocity_mm_s`` (its velocity there).
``toss``, ``camera``, ``render``
    Every parameter of :class:`~coinvision.synth.simulate.TossParams` (the lab frame: x
    right, y up, z toward the camera, before the roll), of
    :class:`~coinvision.synth.camera.CameraParams` (with ``focal_px`` — null if orthographic —
    and ``principal_point`` filled in) and of :class:`~coinvision.synth.render.RenderParams`.
``output``
    ``format`` (png | tiff16 | mp4 | avi) and ``files`` (the frame files, or the video).
``frames``
    One object per frame:

    ``frame``
        Index in the clip.
    ``t``
        Clip time k/fps, s (docs/conventions.md §1); ``t_flight`` is the time since the release.
    ``normal``
        The true heads normal N (unit).
    ``body_e1``
        The body's e₁ axis (the direction, in the coin's plane, of the marker).
    ``alpha``
        α, the angle in the coin's plane from M̂'s projection to e₁, about N, in (−π, π];
        dα/dt = −ω_pr (Theorem 4).
    ``centre_mm``, ``centre_px``
        The coin's centre, camera frame (mm), and its image (u, v) — under perspective the
        image of the centre, which is not the centre of the rim's ellipse.
    ``cos_view``
        N · (unit vector from the coin toward the camera): > 0 heads faces the camera.
    ``rim``
        Image of the coin's mid-plane circle of radius ρ: the ellipse the normals come from.
    ``rim_heads``, ``rim_tails``
        Images of the two face circles (at ±h/2 along N); the silhouette is their hull.
    ``inner``
        Image of the painted disk's boundary on the heads face (radius ``inner_disk_ratio``·ρ
        at +h/2 along N), whether or not it is visible; ``inner_tails`` the tails face's
        (null unless ``render.tails == "painted"``).
    ``marker_uv``
        Image (u, v) of the marker's centre point (null without a marker).
    ``visible_face``
        ``heads`` | ``tails`` | ``edge``: edge when the face's projected area is smaller than
        the rim band's (π·ρ·|cos β| < 2·h·sin β) or |cos β| < 0.02.
    ``in_frame``, ``visible``
        The whole coin is inside the image; some of it is.
    ``occluded``
        The occluder covers part of the coin.
    ``n_subframes``
        Number of sub-frame renders averaged over the exposure (motion blur).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from coinvision.errors import InputError
from coinvision.ingest.metadata import TOSS_JSON, TossMeta
from coinvision.ioutil import atomic_write_bytes, atomic_write_json

log = logging.getLogger(__name__)

TRUTH_JSON = "truth.json"
FORMATS = ("png", "tiff16", "mp4", "avi", "cine", "mraw")
_VIDEO_CODECS = {"mp4": ("mp4v",), "avi": ("FFV1", "MJPG")}
_OUTPUT_GLOBS = ("frame_*.png", "frame_*.tiff", "frame_*.tif", "*.mp4", "*.avi", "*.cine",
                 "*.mraw", "*.cihx",
                 TOSS_JSON, TRUTH_JSON)


def toss_meta(truth: dict[str, Any], *, notes: str = "") -> TossMeta:
    """The ``toss.json`` metadata that a person filming this rendered toss would record."""
    coin = truth["coin"]
    cam = truth["camera"]
    lens: dict[str, Any] = {}   # a distorting lens or an off-centre principal point
    centre = [(truth["width"] - 1) / 2.0, (truth["height"] - 1) / 2.0]
    if cam.get("dist_coeffs") or (cam.get("focal_px") and cam.get("principal_point")
                                  and list(cam["principal_point"]) != centre):
        lens = {"camera_matrix": tuple(tuple(r) for r in cam["camera_matrix"]),
                "dist_coeffs": tuple(cam.get("dist_coeffs") or (0.0,) * 5)}
    return TossMeta(
        **lens,
        rolling_shutter_readout_s=float(cam.get("rolling_shutter_readout_s") or 0.0),
        fps=float(truth["fps"]),
        coin_diameter_mm=2.0 * float(coin["radius_mm"]),
        coin_thickness_mm=float(coin["thickness_mm"]),
        coin_mass_g=float(coin["mass_g"]),
        inner_disk_ratio=float(truth["render"]["inner_disk_ratio"]),
        focal_length_px=truth["camera"].get("focal_px"),
        notes=notes or f"rendered by coinvision (seed {truth.get('seed')})",
    )


def prepare_out_dir(out_dir: str | os.PathLike[str], *, force: bool = False) -> Path:
    """Check (and create) the output folder.

    An existing non-empty folder is refused unless ``force``; with ``force`` the files a
    previous render left there (frame_*.png|tif|tiff, *.mp4, *.avi, toss.json, truth.json)
    are removed, other files are kept.

    Raises
    ------
    InputError
        The path is a file, or a non-empty folder without ``force``.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise InputError(f"{out}: directory exists and is not empty (use --force)")
        for pattern in _OUTPUT_GLOBS:
            for p in out.glob(pattern):
                if p.is_file():
                    p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


def _frame_names(n: int, ext: str) -> list[str]:
    width = max(4, len(str(n - 1)))
    return [f"frame_{k:0{width}d}.{ext}" for k in range(n)]


def _to_uint8(frame: np.ndarray) -> np.ndarray:
    if frame.dtype == np.uint8:
        return frame
    return np.clip(np.rint(frame.astype(float) / 257.0), 0, 255).astype(np.uint8)


def _to_uint16(frame: np.ndarray) -> np.ndarray:
    if frame.dtype == np.uint16:
        return frame
    return frame.astype(np.uint16) * np.uint16(257)


def _encode(frame: np.ndarray, ext: str) -> bytes:
    ok, buf = cv2.imencode(ext, frame)
    if not ok:  # pragma: no cover - opencv always encodes these
        raise OSError(f"cannot encode a frame as {ext}")
    return buf.tobytes()


def _write_video(path: Path, frames: Sequence[np.ndarray], fps: float, fmt: str) -> str:
    """Write ``frames`` as one video at ``path`` atomically; return the codec used."""
    h, w = frames[0].shape[:2]
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    mask = os.umask(0)
    os.umask(mask)
    try:
        for codec in _VIDEO_CODECS[fmt]:
            writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*codec), float(fps),
                                     (w, h), True)
            if writer.isOpened():
                break
            writer.release()
        else:
            raise OSError(f"{path}: this OpenCV cannot write {fmt} video")
        try:
            for f in frames:
                writer.write(cv2.cvtColor(_to_uint8(f), cv2.COLOR_GRAY2BGR))
        finally:
            writer.release()
        os.chmod(tmp, 0o666 & ~mask)  # as coinvision.ioutil: not mkstemp's 0600
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    return codec


def write_toss(out_dir: str | os.PathLike[str], frames: Sequence[np.ndarray],
               truth: dict[str, Any], meta: TossMeta | None = None, *, fmt: str = "png",
               name: str | None = None) -> list[Path]:
    """Write a rendered toss: its frames (or video), ``toss.json`` and ``truth.json``.

    Parameters
    ----------
    out_dir : path
        The toss folder (created if missing; see :func:`prepare_out_dir` for checks).
    frames : sequence of numpy.ndarray
        Grayscale frames, uint8 or uint16, all the same size.
    truth : dict
        From :func:`~coinvision.synth.render.render_toss`; written with an ``output`` field.
    meta : TossMeta or None
        The ``toss.json`` contents; None: :func:`toss_meta` of ``truth``.
    fmt : {"png", "tiff16", "mp4", "avi", "cine", "mraw"}
    name : str or None
        Video file stem (default: the folder's name).

    Returns
    -------
    list of Path
        The files written (frames or video first, then toss.json and truth.json).
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    if not frames:
        raise ValueError("no frames to write")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = meta or toss_meta(truth)
    written: list[Path] = []
    extra: dict[str, Any] = {"format": fmt}
    if fmt in ("png", "tiff16"):
        ext = "png" if fmt == "png" else "tiff"
        for fname, frame in zip(_frame_names(len(frames), ext), frames):
            data = _encode(frame if fmt == "png" else _to_uint16(frame), "." + ext)
            atomic_write_bytes(out / fname, data)
            written.append(out / fname)
    elif fmt in ("cine", "mraw"):
        from coinvision.synth.camera_files import to_bits, write_cine, write_mraw

        stem = name or out.resolve().name or "toss"
        samples = [to_bits(f, 12) for f in frames]
        rate = float(meta.fps or truth["fps"])
        if fmt == "cine":
            written.append(write_cine(out / f"{stem}.cine", samples, rate, packing="packed12"))
        else:
            if rate != round(rate):
                raise ValueError(f"an .mraw header holds an integer frame rate, not {rate:g}")
            written.extend(write_mraw(out / f"{stem}.mraw", samples, int(rate), container=12))
        extra["bit_depth"] = 12
    else:
        stem = name or out.resolve().name or "toss"
        path = out / f"{stem}.{fmt}"
        extra["codec"] = _write_video(path, frames, float(meta.fps or truth["fps"]), fmt)
        written.append(path)
    extra["files"] = [p.name for p in written]
    atomic_write_json(out / TOSS_JSON, meta.to_dict())
    atomic_write_json(out / TRUTH_JSON, {**truth, "output": extra})
    log.info("wrote %d frames (%s) to %s", len(frames), fmt, out)
    return [*written, out / TOSS_JSON, out / TRUTH_JSON]


def read_truth(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read ``truth.json`` (a path to the file, or to the toss folder holding it).

    Raises
    ------
    InputError
        Missing or unreadable file.
    """
    p = Path(path)
    if p.is_dir():
        p = p / TRUTH_JSON
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{p}: cannot read truth: {exc}") from None

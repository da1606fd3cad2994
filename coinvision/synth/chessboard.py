"""Chessboard images for camera calibration, under any camera the coin renderer uses.

A planar board of ``(cols + 1) × (rows + 1)`` squares (``cols × rows`` inner corners, OpenCV's
``patternSize``) of side ``square_mm``, with a white margin of one square, is ray-cast through
:meth:`coinvision.synth.camera.CameraParams.rays` — so the lens distortion, the principal point
and the projection of the coin's renders apply to it unchanged. Pixel centres are sampled
once; pixels where the colour changes within a 3×3 neighbourhood are supersampled on an n×n
grid. The board's frame: origin at the first inner corner, x along the columns, y along the
rows, z = 0 on the board (OpenCV's object points ``(i·square, j·square, 0)``).

:func:`board_poses` draws poses spread over the field; :func:`render_board` draws one image
and returns the true image positions of the inner corners (through the lens).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from coinvision.synth.camera import CameraParams
from coinvision.synth.simulate import rotation_matrix

__all__ = ["BoardPose", "board_poses", "object_points", "render_board", "write_boards"]

_K3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class BoardPose:
    """The board's pose: rotation R (board → camera frame) and the position of its centre,
    mm, in the camera frame (X = +u, Y = −v, Z toward the viewer)."""

    rotation: np.ndarray
    centre_mm: np.ndarray


def object_points(cols: int, rows: int, square_mm: float) -> np.ndarray:
    """The inner corners in the board frame, (cols·rows, 3), mm, OpenCV's order (row by
    row, x fastest)."""
    j, i = np.mgrid[0:rows, 0:cols]
    return np.column_stack((i.ravel() * square_mm, j.ravel() * square_mm,
                            np.zeros(cols * rows))).astype(np.float64)


def _board_to_camera(pose: BoardPose, cols: int, rows: int, square_mm: float,
                     pts: np.ndarray) -> np.ndarray:
    """Board-frame points (n, 3) → camera frame. The board's y axis (rows) points down the
    image and its normal away from the camera when R = I (x right, y down, z away)."""
    flip = np.diag([1.0, -1.0, -1.0])      # board (x right, y down, z away) → camera frame
    mid = np.array([(cols - 1) * square_mm / 2, (rows - 1) * square_mm / 2, 0.0])
    return (pts - mid) @ (pose.rotation @ flip).T + pose.centre_mm


def board_poses(camera: CameraParams, n: int, *, cols: int, rows: int, square_mm: float,
                max_tilt_deg: float = 40.0, seed: int = 0) -> list[BoardPose]:
    """``n`` seeded poses: the board tilted by up to ``max_tilt_deg`` about a random axis in
    its plane, turned by up to ±20° in its plane, its centre spread over the field so that
    the whole board (with its margin) stays in view (at ``camera.distance_mm`` ± 15%)."""
    rng = np.random.default_rng(seed)
    out: list[BoardPose] = []
    half_w = (cols + 1) * square_mm / 2
    half_h = (rows + 1) * square_mm / 2
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 200 * n:
            raise ValueError("the board does not fit in the field: make it smaller")
        axis = rng.normal(size=3)
        axis[2] = 0.0
        tilt = math.radians(rng.uniform(0.3, 1.0) * max_tilt_deg)
        rot = rotation_matrix(axis / np.linalg.norm(axis), tilt) @ \
            rotation_matrix(np.array([0.0, 0.0, 1.0]), math.radians(rng.uniform(-20, 20)))
        depth = camera.distance_mm * rng.uniform(0.85, 1.15)
        s = camera.px_per_mm_at(np.array([0.0, 0.0, -depth]))
        cx = rng.uniform(-0.5, 0.5) * max(camera.width / s - 2 * half_w, 0.0)
        cy = rng.uniform(-0.5, 0.5) * max(camera.height / s - 2 * half_h, 0.0)
        pose = BoardPose(rot, np.array([cx, cy, -depth]))
        corners = np.array([[-1, -1], [cols, -1], [-1, rows], [cols, rows]], float) * square_mm
        uv = camera.project(_board_to_camera(
            pose, cols, rows, square_mm, np.column_stack((corners, np.zeros(4)))))
        if np.all((uv[:, 0] > 2) & (uv[:, 0] < camera.width - 3)
                  & (uv[:, 1] > 2) & (uv[:, 1] < camera.height - 3)):
            out.append(pose)
    return out


def render_board(camera: CameraParams, pose: BoardPose, *, cols: int, rows: int,
                 square_mm: float, supersample: int = 6, noise_sigma: float = 0.0,
                 seed: int = 0, black: float = 30.0, white: float = 225.0,
                 background: float = 110.0) -> tuple[np.ndarray, np.ndarray]:
    """One chessboard image (uint8) and its inner corners' true image positions (n, 2), px.

    Parameters
    ----------
    camera : CameraParams
        Any camera of the renderer (orthographic or perspective, principal point, lens).
    pose : BoardPose
    cols, rows : int
        Inner corners per row and per column.
    square_mm : float
        The squares' side, mm.
    supersample : int, keyword-only
        n×n samples on the pixels an edge crosses.
    noise_sigma : float, keyword-only
        Gaussian noise, grey levels.
    """
    flip = np.diag([1.0, -1.0, -1.0])
    r = pose.rotation @ flip                                   # board → camera
    normal = r[:, 2]
    mid = np.array([(cols - 1) * square_mm / 2, (rows - 1) * square_mm / 2, 0.0])

    def grey(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        o, d = camera.rays(u, v, pose.centre_mm)
        o = np.broadcast_to(o, (len(u), 3))
        d = np.broadcast_to(d, (len(u), 3))
        s = ((pose.centre_mm - o) @ normal) / (d @ normal)
        x = (o + s[:, None] * d - pose.centre_mm) @ r + mid     # board frame
        i = np.floor(x[:, 0] / square_mm)
        j = np.floor(x[:, 1] / square_mm)
        on = (i >= -1) & (i <= cols - 1) & (j >= -1) & (j <= rows - 1)
        margin = (i >= -2) & (i <= cols) & (j >= -2) & (j <= rows)
        out = np.where(margin, white, background)
        return np.where(on & ((i + j) % 2 == 0), black, out)

    h, w = camera.height, camera.width
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    img = grey(uu.ravel(), vv.ravel()).reshape(h, w)
    label = np.round(img).astype(np.uint8)
    edge = cv2.dilate(label, _K3) != cv2.erode(label, _K3)
    ys, xs = np.nonzero(edge)
    if supersample > 1 and ys.size:
        g = (np.arange(supersample) + 0.5) / supersample - 0.5
        ou, ov = np.meshgrid(g, g)
        su = (xs[:, None] + ou.ravel()[None]).ravel()
        sv = (ys[:, None] + ov.ravel()[None]).ravel()
        img[ys, xs] = grey(su, sv).reshape(-1, supersample * supersample).mean(1)
    if noise_sigma > 0:
        img = img + noise_sigma * np.random.default_rng(seed).standard_normal(img.shape)
    corners = camera.project(_board_to_camera(pose, cols, rows, square_mm,
                                              object_points(cols, rows, square_mm)))
    return np.clip(np.round(img), 0, 255).astype(np.uint8), corners


def write_boards(out_dir: str | Path, camera: CameraParams, n: int, *, board: str = "9x6",
                 square_mm: float | None = None, noise_sigma: float = 1.0,
                 seed: int = 0) -> list[Path]:
    """Render ``n`` chessboard images into ``out_dir`` (``board_00.png`` …) and
    ``boards.json``: the camera (truth.json's ``camera`` block), the board and each image's
    true inner corners (px, through the lens). ``square_mm`` None: the board's width is 55% of
    the field at the camera's distance.

    Raises
    ------
    InputError
        ``board`` is not COLSxROWS, or the board does not fit in the field.
    """
    from coinvision.errors import InputError
    from coinvision.ioutil import atomic_write_bytes, atomic_write_json

    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", board)
    if not m or min(int(m.group(1)), int(m.group(2))) < 2:
        raise InputError(f"render: --board must be COLSxROWS inner corners, got {board!r}")
    cols, rows = int(m.group(1)), int(m.group(2))
    if square_mm is None:
        square_mm = 0.55 * camera.width / camera.px_per_mm_at(camera.target) / (cols + 1)
    if not (square_mm > 0 and math.isfinite(square_mm)):
        raise InputError(f"render: --square-mm must be positive, got {square_mm!r}")
    try:
        poses = board_poses(camera, n, cols=cols, rows=rows, square_mm=square_mm, seed=seed)
    except ValueError as exc:
        raise InputError(f"render: {exc}") from None
    out = Path(out_dir)
    paths, records = [], []
    for k, pose in enumerate(poses):
        img, corners = render_board(camera, pose, cols=cols, rows=rows, square_mm=square_mm,
                                    noise_sigma=noise_sigma, seed=seed * 1000 + k)
        p = out / f"board_{k:02d}.png"
        atomic_write_bytes(p, cv2.imencode(".png", img)[1].tobytes())
        paths.append(p)
        records.append({"image": p.name, "corners_px": corners.tolist(),
                        "rotation": pose.rotation.tolist(), "centre_mm": pose.centre_mm.tolist()})
    atomic_write_json(out / "boards.json", {"camera": camera.to_dict(), "board_cols": cols,
                                            "board_rows": rows, "square_mm": square_mm,
                                            "images": records})
    return paths

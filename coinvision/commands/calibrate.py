"""``coinvision calibrate IMAGES --board COLSxROWS --square-mm S [--out FILE]``.

A camera calibration from chessboard images (OpenCV's ``findChessboardCorners``,
``cornerSubPix``, ``calibrateCamera``), written as an OpenCV FileStorage file (``.yml``,
``.yaml`` or ``.json``; default ``calibration.yml`` in the current directory) that toss.json's
``calibration`` field reads: ``camera_matrix`` (3×3, px), ``distortion_coefficients``
(k1, k2, p1, p2, k3: OpenCV's radial-tangential model), ``rms_reprojection_error_px``,
``image_width``, ``image_height``, ``board_cols``, ``board_rows``, ``square_mm``,
``n_images`` (boards found and used). IMAGES are image files, or folders of them.
COLSxROWS counts the board's *inner* corners (a board of 10×7 squares is 9x6). k3 is fixed
at 0 unless ``--k3`` (it is rarely identifiable from a few boards and trades off against k1).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from coinvision.errors import AnalysisError, InputError

_EXTS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add IMAGES, --board, --square-mm, --out, --k3, --json."""
    parser.add_argument("images", metavar="IMAGES", nargs="+",
                        help="chessboard images, or folders of them")
    parser.add_argument("--board", required=True, metavar="COLSxROWS",
                        help="inner corners per row and per column, e.g. 9x6")
    parser.add_argument("--square-mm", type=float, required=True, metavar="S",
                        help="side of a square, mm")
    parser.add_argument("--out", metavar="FILE", default="calibration.yml",
                        help="the calibration file (.yml, .yaml or .json; default "
                             "calibration.yml)")
    parser.add_argument("--k3", action="store_true", help="also fit k3")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _board(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) < 2 or int(m.group(2)) < 2:
        raise InputError(f"--board: expected COLSxROWS inner corners (e.g. 9x6), got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _image_paths(items: list[str]) -> list[Path]:
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in _EXTS)
            if not found:
                raise InputError(f"{p}: no images in the folder")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(f"{p}: no such file or folder")
    return out


def run(args: argparse.Namespace) -> int:
    """Calibrate and write the file; exit 1 if too few boards are found."""
    import json

    import cv2
    import numpy as np

    from coinvision.ioutil import atomic_write_text

    cols, rows = _board(args.board)
    if not (args.square_mm > 0):
        raise InputError(f"--square-mm must be > 0, got {args.square_mm}")
    out = Path(args.out)
    if out.suffix.lower() not in (".yml", ".yaml", ".json"):
        raise InputError(f"{out}: the calibration file must end in .yml, .yaml or .json")
    paths = _image_paths(args.images)
    j, i = np.mgrid[0:rows, 0:cols]     # the inner corners, board frame, mm (OpenCV's order)
    obj = np.column_stack((i.ravel(), j.ravel(), np.zeros(i.size))).astype(np.float32) \
        * np.float32(args.square_mm)
    objs, imgs, used, size = [], [], [], None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise InputError(f"{p}: cannot read the image")
        if size is None:
            size = (img.shape[1], img.shape[0])
        elif (img.shape[1], img.shape[0]) != size:
            raise InputError(f"{p}: image is {img.shape[1]}x{img.shape[0]}, the first was "
                             f"{size[0]}x{size[1]}")
        ok, corners = cv2.findChessboardCorners(
            img, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            print(f"coinvision: warning: {p}: no {cols}x{rows} chessboard found", file=sys.stderr)
            continue
        corners = cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), crit)
        objs.append(obj)
        imgs.append(corners)
        used.append(p)
    if len(used) < 3 or size is None:
        raise AnalysisError(f"{paths[0].parent}: a {cols}x{rows} chessboard was found in "
                            f"{len(used)} of {len(paths)} images; at least 3 are needed")
    flags = 0 if args.k3 else cv2.CALIB_FIX_K3
    rms, k, d, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None, flags=flags)
    d = np.asarray(d, dtype=float).reshape(1, -1)[:, :5]
    fs_text = _filestorage_text(out.suffix.lower(), k, d, float(rms), size, cols, rows,
                                args.square_mm, len(used))
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, fs_text)
    result = {"calibration": str(out), "camera_matrix": k.tolist(),
              "distortion_coefficients": d.ravel().tolist(),
              "rms_reprojection_error_px": float(rms), "n_images": len(used),
              "image_width": size[0], "image_height": size[1]}
    if args.json:
        print(json.dumps(result, indent=2))
    elif not getattr(args, "quiet", False):
        print(f"calibration from {len(used)} of {len(paths)} images ({size[0]}x{size[1]}): "
              f"fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.2f} cy {k[1, 2]:.2f} px; "
              f"k1 {d[0, 0]:.5f} k2 {d[0, 1]:.5f} p1 {d[0, 2]:.5f} p2 {d[0, 3]:.5f} "
              f"k3 {d[0, 4]:.5f}; RMS reprojection error {rms:.3f} px -> {out}")
    return 0


def _filestorage_text(suffix: str, k, d, rms: float, size: tuple[int, int], cols: int,
                      rows: int, square_mm: float, n: int) -> str:
    """The calibration as OpenCV FileStorage text (written to memory, then atomically)."""
    import cv2

    fmt = cv2.FILE_STORAGE_FORMAT_JSON if suffix == ".json" else cv2.FILE_STORAGE_FORMAT_YAML
    fs = cv2.FileStorage(f"calibration{suffix}", cv2.FILE_STORAGE_WRITE
                         | cv2.FILE_STORAGE_MEMORY | fmt)
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", d)
    fs.write("rms_reprojection_error_px", rms)
    fs.write("image_width", int(size[0]))
    fs.write("image_height", int(size[1]))
    fs.write("board_cols", int(cols))
    fs.write("board_rows", int(rows))
    fs.write("square_mm", float(square_mm))
    fs.write("n_images", int(n))
    return fs.releaseAndGetString()

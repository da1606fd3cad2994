"""``toss.json``: what the person filming a toss knew (docs/contract.md).

Fields (all optional in the file):

``fps``
    Frames per second of the recording.
``coin_diameter_mm``, ``coin_thickness_mm``
    The coin's size (default: US half dollar, 30.6 mm and 2.15 mm).
``coin_mass_g``
    The coin's mass (default 11.34 g); only the ratio I₁/I₃ depends on it, and not strongly.
``inner_disk_ratio``
    Radius of the painted white disk over the coin's radius (default 0.5).
``focal_length_px``
    Focal length of a pinhole camera in pixels, if known (null: orthographic).
``camera_matrix``, ``dist_coeffs``
    OpenCV's intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (px) and distortion
    coefficients [k1, k2, p1, p2[, k3[, k4, k5, k6]]] (``docs/camera.md``).
``calibration``
    Path (relative to the toss.json) of an OpenCV FileStorage file (``.yml``, ``.yaml``,
    ``.json``) with ``camera_matrix`` and ``distortion_coefficients``, as ``coinvision
    calibrate`` writes it; values given in toss.json itself take precedence.
``rolling_shutter_readout_s``
    Time from the first to the last image row, s (0: a global shutter).
``notes``
    Free text.
``thrower``, ``session``
    Who tossed the coin and in which session (text; numbers are taken as text). Optional.
``start_face``, ``landed_face``
    ``"heads"`` or ``"tails"``: the face up at the release and when caught. Optional.

Unknown keys are kept in ``extra`` and written back unchanged.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from coinvision.errors import InputError
from coinvision.physics.coin import Coin

TOSS_JSON = "toss.json"

_FLOAT_KEYS = (
    "fps",
    "coin_diameter_mm",
    "coin_thickness_mm",
    "coin_mass_g",
    "inner_disk_ratio",
    "focal_length_px",
)

#: The study fields (optional text; docs/study-json.md): who threw, and what was seen.
STUDY_TEXT_KEYS = ("thrower", "session")
STUDY_FACE_KEYS = ("start_face", "landed_face")
FACES = ("heads", "tails")


def _camera_matrix(value: Any, source: str) -> tuple[tuple[float, float, float], ...] | None:
    if value is None:
        return None
    try:
        rows = tuple(tuple(float(x) for x in row) for row in value)
    except (TypeError, ValueError):
        rows = ()
    if len(rows) != 3 or any(len(r) != 3 for r in rows) \
            or not all(math.isfinite(x) for r in rows for x in r):
        raise InputError(f"{source}: camera_matrix must be 3×3 numbers, got {value!r}")
    (fx, skew, _), (zero, fy, _), last = rows
    if not (fx > 0 and fy > 0) or skew != 0 or zero != 0 or last != (0.0, 0.0, 1.0):
        raise InputError(f"{source}: camera_matrix must be [[fx, 0, cx], [0, fy, cy], "
                         f"[0, 0, 1]] with fx, fy > 0, got {value!r}")
    return rows


def _dist_coeffs(value: Any, source: str) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        coeffs = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        coeffs = ()
    if len(coeffs) not in (4, 5, 8) or not all(math.isfinite(x) for x in coeffs) \
            or isinstance(value, str):
        raise InputError(f"{source}: dist_coeffs must be 4, 5 or 8 numbers "
                         f"[k1, k2, p1, p2, k3, ...], got {value!r}")
    return coeffs


def _calibration(value: Any, source: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{source}: calibration must be a file path, got {value!r}")
    return value


def _readout(value: Any, source: str) -> float:
    if value is None:
        return 0.0
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or value < 0:
        raise InputError(f"{source}: rolling_shutter_readout_s must be a number >= 0, "
                         f"got {value!r}")
    return float(value)


_CAMERA_KEYS = {"camera_matrix": _camera_matrix, "dist_coeffs": _dist_coeffs,
                "calibration": _calibration, "rolling_shutter_readout_s": _readout}


def _beside(path: str, source: str) -> Path:
    """``path`` relative to the directory of the toss.json ``source`` (if it is a file)."""
    p = Path(path)
    src = Path(source)
    return p if p.is_absolute() or not src.is_file() else src.parent / p


def read_calibration(path: str | Path
                     ) -> tuple[tuple[tuple[float, float, float], ...], tuple[float, ...]]:
    """``camera_matrix`` and ``distortion_coefficients`` of an OpenCV FileStorage file.

    Raises
    ------
    InputError
        The file is missing, not a FileStorage file, or lacks a valid 3×3 ``camera_matrix``
        or ``distortion_coefficients`` (the message names the file).
    """
    import cv2

    path = Path(path)
    if path.suffix.lower() not in (".yml", ".yaml", ".json"):
        raise InputError(f"{path}: a calibration file must be .yml, .yaml or .json")
    if not path.is_file():
        raise InputError(f"{path}: calibration file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise InputError(f"{path}: cannot read the calibration file: "
                         f"{str(exc).strip().splitlines()[-1]}") from None
    try:
        if not fs.isOpened():
            raise InputError(f"{path}: cannot read the calibration file")
        k = fs.getNode("camera_matrix").mat()
        d = fs.getNode("distortion_coefficients").mat()
    finally:
        fs.release()
    if k is None:
        raise InputError(f"{path}: no camera_matrix in the calibration file")
    if d is None:
        raise InputError(f"{path}: no distortion_coefficients in the calibration file")
    return (_camera_matrix(k.tolist(), str(path)),  # type: ignore[return-value]
            _dist_coeffs(d.ravel().tolist(), str(path)))


@dataclass(frozen=True)
class TossMeta:
    """Metadata of one toss, as in ``toss.json``. Lengths in mm, fps in 1/s."""

    fps: float | None = None
    coin_diameter_mm: float = 30.6
    coin_thickness_mm: float = 2.15
    coin_mass_g: float = 11.34
    inner_disk_ratio: float = 0.5
    focal_length_px: float | None = None
    camera_matrix: tuple[tuple[float, float, float], ...] | None = None
    dist_coeffs: tuple[float, ...] | None = None
    calibration: str | None = None
    rolling_shutter_readout_s: float = 0.0
    notes: str = ""
    thrower: str | None = None
    session: str | None = None
    start_face: str | None = None
    landed_face: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def coin(self) -> Coin:
        """The coin described by this metadata."""
        return Coin(self.coin_diameter_mm / 2.0, self.coin_thickness_mm, self.coin_mass_g)

    def to_dict(self) -> dict[str, Any]:
        """The ``toss.json`` dictionary (``extra`` keys merged in at the top level)."""
        d = asdict(self)
        extra = d.pop("extra")
        for key in (*STUDY_TEXT_KEYS, *STUDY_FACE_KEYS):  # written only when recorded
            if d[key] is None:
                del d[key]
        return {**d, **extra}

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, source: str = TOSS_JSON) -> TossMeta:
        """Validate and build from a ``toss.json`` dictionary.

        Raises
        ------
        InputError
            A field has the wrong type or an impossible value; the message names ``source``.
        """
        if not isinstance(d, dict):
            raise InputError(f"{source}: expected a JSON object")
        known = {f for f in cls.__dataclass_fields__ if f != "extra"}
        kwargs: dict[str, Any] = {}
        for key in known & d.keys():
            value = d[key]
            if key in _FLOAT_KEYS:
                if value is None and key in ("fps", "focal_length_px"):
                    kwargs[key] = None
                    continue
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise InputError(f"{source}: {key} must be a number, got {value!r}")
                value = float(value)
                if not math.isfinite(value) or value <= 0:
                    raise InputError(f"{source}: {key} must be positive, got {value!r}")
                if key == "inner_disk_ratio" and not value < 1:
                    raise InputError(f"{source}: inner_disk_ratio must be < 1, got {value!r}")
            elif key in _CAMERA_KEYS:
                value = _CAMERA_KEYS[key](value, source)
            elif key == "notes":
                value = "" if value is None else str(value)
            elif key in STUDY_TEXT_KEYS and value is not None:
                if isinstance(value, bool) or not isinstance(value, str | int | float):
                    raise InputError(f"{source}: {key} must be text, got {value!r}")
                value = str(value).strip() or None
            elif key in STUDY_FACE_KEYS and value is not None:
                if not isinstance(value, str) or value.strip().lower() not in FACES:
                    raise InputError(f"{source}: {key} must be 'heads' or 'tails', "
                                     f"got {value!r}")
                value = value.strip().lower()
            kwargs[key] = value
        if kwargs.get("calibration") is not None:
            k_file, d_file = read_calibration(_beside(kwargs["calibration"], source))
            kwargs.setdefault("camera_matrix", k_file)
            kwargs.setdefault("dist_coeffs", d_file)
        if kwargs.get("dist_coeffs") and kwargs.get("camera_matrix") is None \
                and kwargs.get("focal_length_px") is None:
            raise InputError(f"{source}: dist_coeffs needs camera_matrix (or focal_length_px)")
        extra = {k: v for k, v in d.items() if k not in known}
        return cls(**kwargs, extra=extra)

    @classmethod
    def read(cls, path: str | Path) -> TossMeta:
        """Read ``toss.json`` at ``path``; a missing file gives the defaults.

        Raises
        ------
        InputError
            The file exists but is not valid JSON or has invalid fields.
        """
        path = Path(path)
        if not path.exists():
            return cls()
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{path}: cannot read toss metadata: {exc}") from None
        return cls.from_dict(d, source=str(path))

"""``toss.json``: what the person filming a toss knew (GUIDE §8).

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


@dataclass(frozen=True)
class TossMeta:
    """Metadata of one toss, as in ``toss.json``. Lengths in mm, fps in 1/s."""

    fps: float | None = None
    coin_diameter_mm: float = 30.6
    coin_thickness_mm: float = 2.15
    coin_mass_g: float = 11.34
    inner_disk_ratio: float = 0.5
    focal_length_px: float | None = None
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

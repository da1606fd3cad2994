"""Normals: Lemma-1 candidates per frame and sign resolution over time.

``NormalsConfig`` / ``frame_normals`` / ``normals_for_toss`` (candidates), ``resolve_signs``
(sign resolution), ``fit_precession`` (the precession-model fit used by both).
"""

from coinvision.normals.candidates import (
    FrameNormals,
    NormalsConfig,
    frame_normals,
    normals_for_toss,
)
from coinvision.normals.signs import SignResolution, SignsConfig, resolve_signs

__all__ = [
    "FrameNormals",
    "NormalsConfig",
    "SignResolution",
    "SignsConfig",
    "frame_normals",
    "normals_for_toss",
    "resolve_signs",
]

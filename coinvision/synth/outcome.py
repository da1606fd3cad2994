"""Which face is up: at the release and at the catch, from the exact motion.

A coin caught by hand (no bounce) shows heads up when τ = N·K > 0, N the heads normal and K
the lab's up direction (``docs/conventions.md`` §4). The motion is
:class:`coinvision.synth.simulate.RigidMotion` (closed form), with times in s since the
release; the catch is at ``catch_time`` after the release (for a rendered toss, its
``flight_time``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coinvision.synth.simulate import RigidMotion

HEADS = "heads"
TAILS = "tails"


def tau(motion: RigidMotion, t: np.ndarray | float) -> np.ndarray | float:
    """τ(t) = N(t)·K, dimensionless in [−1, 1]; ``t`` in s since the release."""
    v = np.asarray(motion.normal(t)) @ np.asarray(motion.up)
    return float(v) if np.ndim(v) == 0 else v


def face_up(tau_value: np.ndarray | float) -> np.ndarray | str:
    """``"heads"`` where τ > 0, else ``"tails"`` (τ = 0 exactly, edge-on, counts as tails)."""
    v = np.where(np.asarray(tau_value) > 0, HEADS, TAILS)
    return str(v) if v.ndim == 0 else v


@dataclass(frozen=True)
class Outcome:
    """The faces up at the release and at the catch of one toss.

    Attributes
    ----------
    start_face, landed_face : str
        ``"heads"`` or ``"tails"``.
    tau_release, tau_catch : float
        τ = N·K at the release (t = 0) and at the catch.
    catch_time : float
        Time from the release to the catch, s.
    """

    start_face: str
    landed_face: str
    tau_release: float
    tau_catch: float
    catch_time: float

    @property
    def same_side(self) -> bool:
        """Whether the coin landed as it started."""
        return self.start_face == self.landed_face

    def to_dict(self) -> dict[str, object]:
        """JSON-able fields (truth.json's ``outcome``)."""
        return {"start_face": self.start_face, "landed_face": self.landed_face,
                "same_side": self.same_side, "tau_release": self.tau_release,
                "tau_catch": self.tau_catch, "catch_time": self.catch_time}


def toss_outcome(motion: RigidMotion, catch_time: float) -> Outcome:
    """The outcome of a toss caught ``catch_time`` s after the release.

    Raises
    ------
    ValueError
        ``catch_time`` is not positive and finite.
    """
    if not (np.isfinite(catch_time) and catch_time > 0):
        raise ValueError(f"catch time must be positive, got {catch_time!r}")
    t0, t1 = tau(motion, 0.0), tau(motion, float(catch_time))
    return Outcome(start_face=str(face_up(t0)), landed_face=str(face_up(t1)),
                   tau_release=float(t0), tau_catch=float(t1), catch_time=float(catch_time))

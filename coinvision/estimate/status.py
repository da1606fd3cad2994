"""Honest status: is an estimated ψ to be trusted (``ok``) or not (``uncertain``)?

A toss whose ψ was estimated is ``uncertain`` (summary.json and tosses.csv ``status``; the
reasons, joined by "; ", in ``error``) when

- **the estimates disagree**: the reported ψ and another estimate of it (plane fit,
  precession model, Berry phase) differ by more than ``agree_z`` combined standard errors
  (from their 95% intervals) plus ``agree_tol`` (a bias they share, rad);
- **the spin is implausible**: ω_N/2π outside ``rev_s_range`` (rev/s; hand tosses turn at
  30–45 rev/s, the paper's coins at 36–40), or **aliased**: more than ``max_rev_per_frame``
  turns of the normal between frames (at ½ the samples cannot tell the spin from its
  alias);
- **too few frames** back it: fewer than ``min_frames`` frames used;
- **its interval is wide**: the reported ψ's 95% interval is wider than ±``max_halfwidth``
  rad (the sign resolution or the fit could not pin it down; the interval's parts rest on the
  toss's own scatter and their degrees of freedom on its frames, not its revolutions, so a
  short clip is not wide for being short: docs/conventions.md §4, "Intervals");
- **the face cannot be read**: the painted disk was measured in fewer than
  ``min_disk_frames`` frames (glare, a disk that reads mid-grey, or the painted face never
  turned to the camera): which face is seen, and the normals' thickness-free ellipse, then
  rest on the coin's outline alone;
- **the faces cannot be told apart**: the sign resolution found no face cue (both faces
  painted and the heads-only marker seen in too few frames, or no marker at all): which face
  is heads was assumed, so ψ may be π − ψ), or the labelling it chose contradicts the face
  cue in at least half of the frames that carry one (``face_unresolved``; the sign
  resolution's ``unresolved`` entry starting ``face:``; the reason says which);
- **the sign path is ambiguous**: the sign resolution found another labelling (a stretch of
  the flight mirrored Z → −Z) that the motion model cannot rank below the chosen one and
  that moves ψ by at least ``agree_tol`` (its ``alternatives``; the reported interval then
  includes that ψ).

Pure: reads a :class:`~coinvision.estimate.toss.TossEstimate`, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from coinvision.estimate.toss import Z95
from coinvision.normals.signs import FACE_OVERRULED, face_entries


@dataclass(frozen=True, kw_only=True)
class StatusConfig:
    """When a toss is ``uncertain`` (module docstring). Angles in rad, rates in rev/s."""

    agree_z: float = 3.0
    agree_tol: float = 0.002
    rev_s_range: tuple[float, float] = (5.0, 100.0)
    max_rev_per_frame: float = 0.35
    min_frames: int = 15
    max_halfwidth: float = 0.02
    min_disk_frames: int = 5
    face_unresolved: bool = True


@dataclass(frozen=True)
class TossStatus:
    """``status`` (``ok`` | ``uncertain``) and the reasons (empty when ok)."""

    status: str
    reasons: tuple[str, ...] = ()

    @property
    def error(self) -> str | None:
        """summary.json's ``error`` for this status: the reasons, or None when ok."""
        return "; ".join(self.reasons) if self.reasons else None


def _se(ci: Any) -> float:
    if ci is None:
        return math.nan
    lo, hi = float(ci[0]), float(ci[1])
    return (hi - lo) / (2.0 * Z95)


def toss_status(est: Any, fps: float, config: StatusConfig | None = None, *,
                disk_frames: int | None = None) -> TossStatus:
    """The status of an estimated toss (module docstring).

    Parameters
    ----------
    est : TossEstimate
        ``psi``, ``psi_ci95``, ``psi_method``, the three estimates with their intervals,
        ``omega_n_rev_s`` and ``frames_used``.
    fps : float
        The clip's frame rate, 1/s.
    config : StatusConfig
    disk_frames : int, optional
        Frames in which the painted disk was measured (None: not checked).
    """
    cfg = config or StatusConfig()
    reasons: list[str] = []
    others = {"plane": (est.psi_plane, est.psi_plane_ci95),
              "model": (est.psi_model, est.psi_model_ci95),
              "berry": (est.psi_berry, est.psi_berry_ci95)}
    se_rep = _se(est.psi_ci95)
    for name, (psi, ci) in others.items():
        if name == est.psi_method or psi is None or not math.isfinite(psi):
            continue
        se = _se(ci)
        if not (math.isfinite(se) and math.isfinite(se_rep)):
            continue
        tol = cfg.agree_z * math.hypot(se, se_rep) + cfg.agree_tol
        d = float(psi) - float(est.psi)
        if abs(d) > tol:
            reasons.append(f"psi estimates disagree: {name} {psi:.4f} vs {est.psi_method} "
                           f"{est.psi:.4f} rad (beyond {tol:.4f})")
    rev = est.omega_n_rev_s
    if rev is not None and math.isfinite(rev):
        lo, hi = cfg.rev_s_range
        if not lo <= rev <= hi:
            reasons.append(f"implausible spin rate {rev:.1f} rev/s (outside {lo:g}-{hi:g})")
        if fps > 0 and rev / fps > cfg.max_rev_per_frame:
            reasons.append(f"spin {rev:.1f} rev/s is {rev / fps:.2f} turns per frame at "
                           f"{fps:g} fps (aliased?)")
    half = 0.5 * (float(est.psi_ci95[1]) - float(est.psi_ci95[0]))
    if not half <= cfg.max_halfwidth:
        reasons.append(f"psi interval ±{half:.4f} rad wider than ±{cfg.max_halfwidth:g}")
    if disk_frames is not None and disk_frames < cfg.min_disk_frames:
        reasons.append(f"the painted disk was measured in only {disk_frames} frames (fewer "
                       f"than {cfg.min_disk_frames}): the face cannot be read")
    signs = getattr(est, "sign_resolution", None) or {}
    unresolved = signs.get("unresolved", ())
    face = face_entries(unresolved)
    if cfg.face_unresolved and face:
        if any(u.startswith(FACE_OVERRULED) for u in face):
            why = ("the labelling chosen contradicts the face cue in most of the frames "
                   "that carry it")
        else:
            why = "no face cue: both faces look alike and the marker was seen in too few frames"
        reasons.append(f"heads and tails cannot be told apart ({why}); the labelling may "
                       "be swapped (psi -> pi - psi)")
    alts = signs.get("alternatives", ())
    shifts = [float(a["delta_psi"]) for a in alts
              if abs(float(a["delta_psi"])) >= cfg.agree_tol]
    if shifts:
        worst = max(shifts, key=abs)
        reasons.append(f"the sign path is ambiguous: another labelling fits as well and "
                       f"moves psi by {worst:+.4f} rad")
    if est.frames_used < cfg.min_frames:
        reasons.append(f"only {est.frames_used} frames used (fewer than {cfg.min_frames})")
    return TossStatus("uncertain" if reasons else "ok", tuple(reasons))

"""``summary.json`` for one toss, and the short human summary printed by ``coinvision TOSS``.

summary.json fields (docs/contract.md; angles in radians, rates in rev/s; null where not available):

``toss``            name of the toss (its directory's name, or the video's stem)
``source``          the path analysed
``status``          "ok"; "uncertain" when ψ was estimated but is not to be trusted
                    (coinvision.estimate.status); "error" when the toss could not be analysed
``error``           the one-line reason for status "error" or "uncertain", else null
``flight``          the flight window: first_frame, last_frame, release_t, end_t (s), end
                    (catch | left_frame | clip_end); null when none was found
``segmentation``    how the coin was segmented: method (background | threshold), reason,
                    the sample's scores (coinvision.measure.background)
``frames_total``    frames in the clip (readable or not)
``frames_used``     frames whose normal entered the estimates
``fps``, ``fps_source``  frame rate used, and where it came from (option, toss.json,
                    timestamps, header, video, default)
``camera_file``     a camera or video file's header: format, bit_depth, frame_rate_header,
                    frame_rate_timestamps, exposure_s, model (null where it says nothing);
                    null for image frames (docs/file-formats.md)
``psi``             the reported ψ ∈ [0, π]: angle between the heads normal and the angular
                    momentum M̂ (M̂ oriented so the normal turns counter-clockwise about it)
``psi_folded``      min(ψ, π − ψ): what p depends on
``psi_ci95``        [lo, hi] 95% interval of ψ
``psi_method``      which estimate ``psi`` is: "model", "plane" or "berry"
``psi_plane``, ``psi_plane_ci95``  the paper's plane fit ψ = arccos d, bootstrap interval
``psi_model``, ``psi_model_ci95``  the precession-model fit of N(t)
``psi_berry``, ``psi_berry_ci95``  from the orientation marker's Berry phase (null without one)
``agreement``       how the estimates agree (text and the largest difference, rad)
``omega_n_rev_s``, ``omega_n_rev_s_ci95``  the normal's turning rate ω_N / 2π
``phi``             angle between the up direction K and M̂ (null if K unknown)
``p``, ``p_ci95``   p(ψ), Theorem 2: chance of landing as started, and its interval
``p_psi_phi``       p(ψ, φ), Theorem 2* (start orientation at angle φ from M̂)
``calibration``     the two-circle check: ``ok``, ``model``, ``verdict`` and its figures
``sign_resolution`` method, counts per step, chosen candidate per frame
``face_labels``     "known" when a face cue told heads from tails; "unknown" when none did
                    (e.g. both faces painted, the heads-only marker seen in too few frames):
                    ``psi`` may then be π − ψ (``psi_folded`` is unaffected), frames.csv's
                    ``heads_visible`` is empty and its normals are the face taken as heads;
                    null without an estimate (coinvision.pipeline.face_labels)
``warnings``        list of one-line warnings
``pipeline``        name, source, and every stage's settings
``version``         coinvision's version
``plots``           whether the figures and report.html were written
``start_face_observed``  ``heads``/``tails``: the face up in the first flight frame (sign of
                    τ = N·K), null where not read; ``start_face_observed_frame``, ``_tau``,
                    ``_note`` say where and how (docs/study-json.md)
"""

from __future__ import annotations

import math
from typing import Any

SUMMARY_KEYS = (
    "toss", "source", "frames_total", "frames_used", "fps", "psi", "psi_folded", "psi_ci95",
    "psi_method", "psi_plane", "psi_model", "psi_berry", "omega_n_rev_s", "phi", "p", "p_ci95",
    "p_psi_phi", "calibration", "sign_resolution", "warnings", "pipeline", "version",
)
"""The keys docs/contract.md guarantees, in order (summary.json has these and more)."""


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}f}"


def _interval(ci: Any, digits: int = 4) -> str:
    if not ci or any(v is None for v in ci):
        return ""
    return f" [{_fmt(ci[0], digits)}, {_fmt(ci[1], digits)}]"


def format_summary(summary: dict[str, Any]) -> str:
    """The short human summary of one toss (a few lines, no trailing newline)."""
    s = summary
    lines = [f"toss {s['toss']}  ({s['source']})"]
    if summary.get("status") == "error":
        lines.append(f"  not analysed: {summary.get('error')}")
    else:
        method = summary.get("psi_method") or "?"
        lines.append(f"  psi   = {_fmt(summary.get('psi'))} rad{_interval(summary.get('psi_ci95'))}"
                     f"  (95%, {method}; folded {_fmt(summary.get('psi_folded'))})")
        parts = [f"{k} {_fmt(s.get('psi_' + k))}" for k in ("plane", "model", "berry")]
        lines.append("          " + ", ".join(parts))
        lines.append(f"  p     = {_fmt(summary.get('p'))}{_interval(summary.get('p_ci95'))}"
                     f"   p(psi, phi) = {_fmt(summary.get('p_psi_phi'))}"
                     f" (phi = {_fmt(summary.get('phi'), 3)} rad)")
        lines.append(f"  omega_N = {_fmt(summary.get('omega_n_rev_s'), 1)} rev/s")
        if summary.get("status") == "uncertain":
            lines.append(f"  status: uncertain: {summary.get('error')}")
    lines.append(f"  frames used {s.get('frames_used', 0)} of {s.get('frames_total', 0)}"
                 f" at {_fmt(s.get('fps'), 1)} fps ({s.get('fps_source', '?')})")
    calib = summary.get("calibration") or {}
    if calib.get("verdict"):
        lines.append(f"  calibration: {calib['verdict']}")
    for w in summary.get("warnings") or []:
        lines.append(f"  warning: {w}")
    return "\n".join(lines)

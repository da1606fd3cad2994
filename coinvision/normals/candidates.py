"""Per frame: the four Lemma-1 candidate normals, their allowed subset and their uncertainty.

Conventions (GUIDE §1): image (u, v) px, u right, v down; camera frame X = +u, Y = −v, Z toward
the viewer; ellipse angle θ ∈ [0, π) of the major axis from +u toward +v. N is the unit normal
of the *heads* face. Candidate rows are in the order of
:data:`coinvision.geometry.disk_normals.SIGN_PATTERNS`: (σ₁, σ₂) = (+,+), (−,+), (+,−), (−,−)
of N = (σ₁·sin β·m̂_X, σ₁·sin β·m̂_Y, σ₂·cos β), m̂ = (sin θ, cos θ, 0) (GUIDE §2).

Which ellipse
    The painted inner disk lies on the face, so its b/a is exactly cos β; it is used where it is
    fitted and trustworthy. Otherwise the rim (the silhouette of a cylinder of thickness h): its
    minor semi-axis is ≈ a·cos β + (h/2)·sin β·s with s = a/ρ px/mm, i.e.
    b/a = cos β + k·sin β, k = h/(2ρ); this is solved for β (``model_thickness``).
    Where the measure stage fitted the mid-plane ellipse under the thick silhouette
    (``FrameMeasurement.rim_mid``), that ellipse's b/a is cos β itself and is used instead
    (``model_thickness``); its a is also the px/mm scale (the silhouette's a is inflated).
Cues
    Face (σ₂), by a *face rule* (:func:`decide_face_rule` chooses one per toss):
    ``heads`` (one face painted): disk or marker seen ⇒ N_Z > 0; neither seen although the
    view is open enough that the disk would be (b/a ≥ ``face_cue_min_ratio``) ⇒ N_Z < 0.
    ``marker`` (both faces painted, or the disk not decisive): marker seen ⇒ N_Z > 0 only.
    ``none``: no face cue. A painted tails face shows a white disk too, so the disk alone is
    a face cue only when frames without it show that the other face is unpainted.
    Tilt (σ₁): the painted disk lies h/2 above the coin's mid-plane, whose image is the rim
    silhouette's centre; so the inner ellipse's centre is offset from the rim's by
    (h/2)·s·(V_X, −V_Y) px, V = the normal of the face seen (V_Z > 0). Its component along the
    image of m̂, (sin θ, −cos θ), is σ₁σ₂·(h/2)·s·sin β: where it is significant it fixes σ₁σ₂.
Uncertainty (delta method)
    A change dc of the ratio moves N along the meridian by dβ = dc/(dc/dβ); a change dθ moves
    it across by sin β·dθ. ``se_tilt`` and ``se_azimuth`` are these two angular standard errors
    (rad), in the directions ∂N/∂β and ẑ × N; ``se`` is their quadrature sum.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from coinvision.geometry.disk_normals import (
    EDGE_ON_RATIO,
    FACE_ON_RATIO,
    SIGN_PATTERNS,
    normal_candidates_array,
)
from coinvision.geometry.ellipse import EllipseFit
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.types import FrameMeasurement

__all__ = [
    "FACE_RULES",
    "FrameNormals",
    "NormalsConfig",
    "apply_face_rule",
    "decide_face_rule",
    "frame_normals",
    "normals_for_toss",
    "ratio_se_from_fit",
    "rim_tilt",
]

log = logging.getLogger(__name__)

SOURCES = ("auto", "inner", "rim")
FACE_RULES = ("auto", "heads", "marker", "none")


@dataclass(frozen=True)
class NormalsConfig:
    """Settings of the normals stage (all keyword-only).

    Parameters
    ----------
    source : {"auto", "inner", "rim"}
        Ellipse to take the normal from: ``auto`` = the inner disk where trustworthy, else the
        rim; ``inner`` = inner disk only (frames without one get no candidates); ``rim`` = the
        rim only (the paper's choice).
    model_thickness : bool
        Solve the rim's b/a = cos β + (h/2ρ)·sin β for β (else b/a = cos β, thickness ignored).
    face_cue, tilt_cue : bool
        Use the face evidence to fix σ₂, and the inner/rim centre offset to fix σ₁σ₂.
    face_rule : {"auto", "heads", "marker", "none"}
        How the face evidence fixes σ₂ (module docstring); ``auto``: chosen per toss by
        :func:`decide_face_rule` in :func:`normals_for_toss` (a single frame uses ``heads``).
    face_cue_min_ratio : float
        Under the ``heads`` rule, a frame without disk or marker is taken as showing the
        unpainted face only if its b/a is at least this (the disk is found reliably there).
    face_rule_min_frames, face_rule_min_fraction : int, float
        :func:`decide_face_rule`: the ``heads`` rule needs at least this many (and this
        fraction of the open frames) without the disk; the ``marker`` rule needs this many
        marker frames.
    tilt_cue_z : float
        The offset's component along m̂ must exceed this many standard errors ...
    tilt_cue_min_fraction : float
        ... and this fraction of its expected size (h/2)·s·sin β, and agree with it in size
        within ``tilt_cue_tolerance`` (a fraction of the expected size, plus 3 standard errors).
    tilt_cue_tolerance : float
        See above.
    inner_max_rms_px : float
        An inner fit with a larger RMS residual (px) is not trusted.
    inner_size_tolerance : float
        The inner fit's semi-major axis must be within this relative tolerance of
        inner_disk_ratio × the rim's (when the rim is fitted).
    inner_min_a_px : float
        Smallest inner semi-major axis (px) trusted.
    face_on_ratio, edge_on_ratio : float
        b/a thresholds for the ``face_on`` / ``edge_on`` flags (GUIDE §2).
    default_se_ratio, default_se_theta : float
        Standard errors of b/a and θ (rad) used where a fit's covariance is missing or invalid.
    se_floor : float
        Angular standard error floor, rad, added in quadrature (model error of the ellipse).
    se_max : float
        Cap on the angular standard errors, rad (face-on frames have ill-defined tilt).
    """

    source: str = "auto"
    model_thickness: bool = True
    face_cue: bool = True
    tilt_cue: bool = True
    face_rule: str = "auto"
    face_cue_min_ratio: float = 0.3
    face_rule_min_frames: int = 3
    face_rule_min_fraction: float = 0.1
    tilt_cue_z: float = 4.0
    tilt_cue_min_fraction: float = 0.3
    tilt_cue_tolerance: float = 0.6
    inner_max_rms_px: float = 1.5
    inner_size_tolerance: float = 0.2
    inner_min_a_px: float = 3.0
    face_on_ratio: float = FACE_ON_RATIO
    edge_on_ratio: float = EDGE_ON_RATIO
    default_se_ratio: float = 0.003
    default_se_theta: float = math.radians(0.5)
    se_floor: float = math.radians(0.02)
    se_max: float = 1.0

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"NormalsConfig.source must be one of {SOURCES}, got {self.source!r}")
        if self.face_rule not in FACE_RULES:
            raise ValueError(f"NormalsConfig.face_rule must be one of {FACE_RULES}, "
                             f"got {self.face_rule!r}")
        if not (self.se_floor >= 0 and self.se_max > 0 and self.tilt_cue_z > 0):
            raise ValueError(f"invalid NormalsConfig: {self}")


@dataclass(frozen=True)
class FrameNormals:
    """One frame's candidate normals (camera frame, GUIDE §1–2).

    Parameters
    ----------
    frame : int
        Index of the frame in the clip.
    t : float
        Time, s.
    candidates : numpy.ndarray
        (4, 3) unit candidate normals in SIGN_PATTERNS order; NaN where the frame has none.
    allowed : numpy.ndarray
        (4,) bool: candidates consistent with the face and tilt cues (all False: no candidates).
    se : float
        Angular standard error of each candidate, rad (quadrature of the two below).
    se_tilt, se_azimuth : float
        Angular standard errors along ∂N/∂β (tilt) and along ẑ × N (azimuth), rad.
    tilt : float
        β, rad, the angle between the normal and the line of sight, in [0, π/2].
    source : str
        ``"inner"``, ``"rim"`` or ``"none"``.
    flags : frozenset of str
        The measurement's flags plus ``face_on`` / ``edge_on`` from this ratio, ``face_cue``,
        ``tilt_cue`` (which cues fixed signs), ``inner_rejected`` (inner fit not trusted).
    centre_uv : tuple of float or None
        Image of the coin's mid-plane centre (the rim's centre), px.
    face_centre_uv : tuple of float or None
        Image of the centre of the face seen: the inner disk's centre where it was used, else
        the rim's centre (the thickness offset then depends on the candidate), px.
    scale : float
        s, px per mm (rim semi-major axis / coin radius), NaN if unknown.
    tilt_offset_z : float
        Signed significance of the inner/rim centre offset along m̂ (NaN if not measured).
    disk_seen : bool or None
        The painted disk was fitted and trusted (True); not found although the view is open
        (b/a ≥ ``face_cue_min_ratio``, False); undecidable (None).
    marker_seen : bool
        The measure stage found the orientation marker.
    face_sign : int
        The face cue applied to ``allowed``: +1 (N_Z > 0), −1 (N_Z < 0), 0 (none).
    face_rule : str
        The face rule that set ``face_sign``.
    allowed_no_face : numpy.ndarray or None
        (4,) the candidates allowed by the tilt cue alone (for re-resolving without the face
        cue).
    """

    frame: int
    t: float
    candidates: np.ndarray = field(repr=False)
    allowed: np.ndarray
    se: float
    se_tilt: float
    se_azimuth: float
    tilt: float
    source: str
    flags: frozenset[str] = field(default_factory=frozenset)
    centre_uv: tuple[float, float] | None = None
    face_centre_uv: tuple[float, float] | None = None
    scale: float = float("nan")
    tilt_offset_z: float = float("nan")
    disk_seen: bool | None = None
    marker_seen: bool = False
    face_sign: int = 0
    face_rule: str = "heads"
    allowed_no_face: np.ndarray | None = field(default=None, repr=False)

    @property
    def has_candidates(self) -> bool:
        """True if the frame has candidate normals."""
        return self.source != "none"


def ratio_se_from_fit(fit: EllipseFit) -> tuple[float, float] | None:
    """Standard errors of b/a and θ (rad) of an ellipse fit, by the delta method on its cov.

    Uses ``fit.se_axis_ratio`` / ``fit.se_theta`` if the fit provides them; otherwise
    var(b/a) = (var b − 2c·cov(a, b) + c²·var a)/a² with c = b/a. None if unavailable.
    """
    se_c = getattr(fit, "se_axis_ratio", None)
    se_t = getattr(fit, "se_theta", None)
    if se_c is not None and se_t is not None:
        se_c, se_t = float(se_c), float(se_t)
        if math.isfinite(se_c) and math.isfinite(se_t) and se_c >= 0 and se_t >= 0:
            return se_c, se_t
    cov = getattr(fit, "cov", None)
    if cov is None:
        return None
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (5, 5) or not np.all(np.isfinite(cov)):
        return None
    e = fit.ellipse
    c = e.b / e.a
    var_c = (cov[3, 3] - 2 * c * cov[2, 3] + c * c * cov[2, 2]) / (e.a * e.a)
    var_t = cov[4, 4]
    if var_c < 0 or var_t < 0:
        return None
    return math.sqrt(var_c), math.sqrt(var_t)


def rim_tilt(axis_ratio: float, thickness_ratio_half: float) -> tuple[float, float]:
    """Tilt β of a coin from its silhouette's b/a, with the thickness modelled.

    Solves b/a = cos β + k·sin β (k = h/(2ρ)) on the branch β ≥ 2·atan k (b/a ≤ 1), i.e.
    β = atan k + arccos((b/a)/√(1 + k²)), clipped to [0, π/2].

    Parameters
    ----------
    axis_ratio : float
        Observed b/a of the rim silhouette.
    thickness_ratio_half : float
        k = h/(2ρ) (0 ignores the thickness: β = arccos(b/a)).

    Returns
    -------
    beta : float
        rad.
    dbeta_dratio : float
        dβ/d(b/a) (≤ 0; −inf where ill-conditioned).
    """
    k = float(thickness_ratio_half)
    r = math.hypot(1.0, k)
    x = min(max(axis_ratio / r, -1.0), 1.0)
    beta = math.atan(k) + math.acos(x)
    sin_arg = math.sqrt(max(0.0, 1.0 - x * x))
    deriv = -1.0 / (r * sin_arg) if sin_arg > 0 else -math.inf
    if beta > math.pi / 2:
        beta = math.pi / 2
    return beta, deriv


def _centre(fit: EllipseFit) -> np.ndarray:
    return np.array([fit.ellipse.cx, fit.ellipse.cy], dtype=float)


def _centre_cov(fit: EllipseFit, default_var: float) -> np.ndarray:
    cov = getattr(fit, "cov", None)
    if cov is not None:
        cov = np.asarray(cov, dtype=float)
        if cov.shape == (5, 5) and np.all(np.isfinite(cov[:2, :2])):
            return cov[:2, :2]
    return np.eye(2) * default_var


def _inner_trusted(m: FrameMeasurement, meta: TossMeta, cfg: NormalsConfig) -> bool:
    fit = m.inner
    if fit is None or not fit:
        return False
    e = fit.ellipse
    if not (e.a >= cfg.inner_min_a_px and e.b > 0 and fit.rms <= cfg.inner_max_rms_px):
        return False
    if m.rim is not None and m.rim:
        expect = meta.inner_disk_ratio * m.rim.ellipse.a
        if abs(e.a - expect) > cfg.inner_size_tolerance * expect:
            return False
        scale = m.rim.ellipse.a / (meta.coin_diameter_mm / 2.0)
        max_off = 0.5 * meta.coin_thickness_mm * scale + 3.0 + 0.1 * m.rim.ellipse.a
        if float(np.hypot(e.cx - m.rim.ellipse.cx, e.cy - m.rim.ellipse.cy)) > max_off:
            return False
    return True


def _none(m: FrameMeasurement, flags: set[str]) -> FrameNormals:
    nan = float("nan")
    return FrameNormals(frame=int(m.frame), t=float(m.t), candidates=np.full((4, 3), nan),
                        allowed=np.zeros(4, dtype=bool), se=nan, se_tilt=nan, se_azimuth=nan,
                        tilt=nan, source="none", flags=frozenset(flags))


def frame_normals(m: FrameMeasurement, meta: TossMeta | None = None, *,
                  config: NormalsConfig | None = None,
                  face_rule: str | None = None) -> FrameNormals:
    """The four candidate normals of one frame, their cues and standard errors.

    Parameters
    ----------
    m : FrameMeasurement
        The frame's ellipses (GUIDE §1 convention) and face evidence.
    meta : TossMeta, optional
        Coin dimensions (ρ, h) and inner_disk_ratio; default: US half dollar, ratio 0.5.
    config : NormalsConfig, optional, keyword-only
    face_rule : {"heads", "marker", "none"}, optional, keyword-only
        Face rule (module docstring); default ``config.face_rule``, ``heads`` if that is
        ``auto`` (one frame cannot tell whether both faces are painted).

    Returns
    -------
    FrameNormals
        ``source == "none"`` (no candidates) when the frame is unusable.
    """
    cfg = config or NormalsConfig()
    meta = meta or TossMeta()
    flags = set(m.flags) - {"face_on", "edge_on"}
    rim_ok = m.usable and m.rim is not None and bool(m.rim) and m.rim.ellipse.a > 0
    inner_ok = cfg.source in ("auto", "inner") and _inner_trusted(m, meta, cfg)
    if m.inner is not None and m.inner and not inner_ok and cfg.source != "rim":
        flags.add("inner_rejected")
    if cfg.source == "inner" and not inner_ok:
        return _none(m, flags)
    if not inner_ok and not rim_ok:
        return _none(m, flags)
    radius_mm = meta.coin_diameter_mm / 2.0
    if inner_ok:
        fit, source = m.inner, "inner"
        c = min(max(fit.ellipse.b / fit.ellipse.a, 0.0), 1.0)
        beta = math.acos(c)
        sin_b = math.sin(beta)
        dbeta_dc = -1.0 / sin_b if sin_b > 0 else -math.inf
    elif cfg.model_thickness and m.rim_mid is not None and m.rim_mid and m.rim_mid.ellipse.a > 0:
        fit, source = m.rim_mid, "rim"
        c = min(max(fit.ellipse.b / fit.ellipse.a, 0.0), 1.0)
        beta = math.acos(c)
        sin_b = math.sin(beta)
        dbeta_dc = -1.0 / sin_b if sin_b > 0 else -math.inf
    else:
        fit, source = m.rim, "rim"
        c_obs = min(max(fit.ellipse.b / fit.ellipse.a, 0.0), 1.0)
        k = 0.5 * meta.coin_thickness_mm / radius_mm if cfg.model_thickness else 0.0
        beta, dbeta_dc = rim_tilt(c_obs, k)
    theta = fit.ellipse.theta
    ses = ratio_se_from_fit(fit)
    se_c, se_th = ses if ses is not None else (cfg.default_se_ratio, cfg.default_se_theta)
    sin_b, cos_b = math.sin(beta), math.cos(beta)
    se_tilt = abs(dbeta_dc) * se_c if math.isfinite(dbeta_dc) else math.inf
    se_tilt = min(math.hypot(se_tilt, cfg.se_floor), cfg.se_max)
    se_az = min(math.hypot(sin_b * se_th, cfg.se_floor), cfg.se_max)
    cands = normal_candidates_array(cos_b, theta)[0]
    ratio = cos_b
    if ratio > cfg.face_on_ratio:
        flags.add("face_on")
    if ratio < cfg.edge_on_ratio:
        flags.add("edge_on")
    allowed = np.ones(4, dtype=bool)
    disk_seen: bool | None = None
    if inner_ok:
        disk_seen = True
    elif (m.inner is None and (m.heads_visible is False or "inner_missing" in m.flags)
          and ratio >= cfg.face_cue_min_ratio and "edge_on" not in flags):
        disk_seen = False
    marker_seen = m.marker_uv is not None
    centre = face_centre = None
    scale = float("nan")
    z_off = float("nan")
    if rim_ok:
        centre = (float(m.rim.ellipse.cx), float(m.rim.ellipse.cy))
        face_centre = centre
        mid_ok = m.rim_mid is not None and bool(m.rim_mid) and m.rim_mid.ellipse.a > 0
        scale = (m.rim_mid if mid_ok else m.rim).ellipse.a / radius_mm
    if inner_ok:
        face_centre = (float(m.inner.ellipse.cx), float(m.inner.ellipse.cy))
        if not rim_ok:
            scale = m.inner.ellipse.a / (meta.inner_disk_ratio * radius_mm)
    if inner_ok and rim_ok:
        off = _centre(m.inner) - _centre(m.rim)
        d_img = np.array([math.sin(theta), -math.cos(theta)])  # image of m̂
        proj = float(off @ d_img)
        default_var = 0.05 ** 2
        var = float(d_img @ (_centre_cov(m.inner, default_var)
                             + _centre_cov(m.rim, default_var)) @ d_img)
        se_proj = math.sqrt(max(var, 1e-12))
        z_off = proj / se_proj
        expect = 0.5 * meta.coin_thickness_mm * scale * sin_b
        if (cfg.tilt_cue and abs(z_off) >= cfg.tilt_cue_z
                and abs(proj) >= cfg.tilt_cue_min_fraction * expect
                and abs(abs(proj) - expect) <= cfg.tilt_cue_tolerance * expect + 3 * se_proj):
            s12 = 1.0 if proj > 0 else -1.0  # σ₁σ₂
            tilt_allowed = SIGN_PATTERNS[:, 0] * SIGN_PATTERNS[:, 1] == s12
            allowed &= tilt_allowed
            flags.add("tilt_cue")
    fn = FrameNormals(frame=int(m.frame), t=float(m.t), candidates=cands, allowed=allowed,
                      se=float(math.hypot(se_tilt, se_az)), se_tilt=float(se_tilt),
                      se_azimuth=float(se_az), tilt=float(beta), source=source,
                      flags=frozenset(flags), centre_uv=centre, face_centre_uv=face_centre,
                      scale=float(scale), tilt_offset_z=float(z_off), disk_seen=disk_seen,
                      marker_seen=marker_seen, allowed_no_face=allowed.copy())
    rule = face_rule or (cfg.face_rule if cfg.face_rule != "auto" else "heads")
    return apply_face_rule(fn, rule if cfg.face_cue else "none")


def _face_sign(fn: FrameNormals, rule: str) -> int:
    if rule == "heads":
        if fn.marker_seen or fn.disk_seen:
            return 1
        return -1 if fn.disk_seen is False else 0
    if rule == "marker":
        return 1 if fn.marker_seen else 0
    return 0


def apply_face_rule(fn: FrameNormals, rule: str) -> FrameNormals:
    """``fn`` with its face cue set by ``rule`` ("heads", "marker" or "none").

    ``allowed`` becomes ``allowed_no_face`` restricted to the face's sign of N_Z (if that
    leaves none, the face cue is dropped for the frame); the ``face_cue`` flag is set where
    a cue applies.
    """
    if rule not in FACE_RULES[1:]:
        raise ValueError(f"face rule must be one of {FACE_RULES[1:]}, got {rule!r}")
    if not fn.has_candidates:
        return replace(fn, face_rule=rule)
    base = fn.allowed_no_face if fn.allowed_no_face is not None else np.ones(4, bool)
    sign = _face_sign(fn, rule)
    flags = set(fn.flags) - {"face_cue"}
    allowed = base.copy()
    if sign and abs(float(fn.candidates[0, 2])) > 1e-9:  # exactly edge-on: same candidates
        face_ok = fn.candidates[:, 2] * sign >= 0
        if np.any(allowed & face_ok):
            allowed &= face_ok
            flags.add("face_cue")
        else:
            sign = 0
    else:
        sign = 0
    if not np.any(allowed):  # contradictory cues: trust none
        allowed[:] = True
    return replace(fn, allowed=allowed, face_sign=int(sign), face_rule=rule,
                   flags=frozenset(flags))


def decide_face_rule(fns: Sequence[FrameNormals], config: NormalsConfig | None = None
                     ) -> tuple[str, str]:
    """The face rule for a toss, from its frames' evidence, and why (module docstring).

    ``heads`` if enough open frames show no disk (so a face is unpainted and the disk, where
    seen, marks heads); else ``marker`` if the marker was seen in enough frames (both faces
    may be painted: only the marker marks heads); else ``none`` (the disk is seen on every
    open frame: it cannot say which face is which).
    """
    cfg = config or NormalsConfig()
    n_yes = sum(1 for f in fns if f.disk_seen is True)
    n_no = sum(1 for f in fns if f.disk_seen is False)
    n_marker = sum(1 for f in fns if f.marker_seen and f.has_candidates)
    k = cfg.face_rule_min_frames
    counts = f"{n_yes} open frames with the disk, {n_no} without, {n_marker} with the marker"
    if n_no >= max(k, cfg.face_rule_min_fraction * (n_yes + n_no)):
        return "heads", f"one face painted ({counts})"
    if n_marker >= k:
        return "marker", f"the disk does not tell the faces apart; marker only ({counts})"
    return "none", f"no face cue ({counts})"


def normals_for_toss(measurements: Sequence[FrameMeasurement], meta: TossMeta | None = None, *,
                     config: NormalsConfig | None = None) -> list[FrameNormals]:
    """:func:`frame_normals` of every measurement, in time order.

    The face rule is ``config.face_rule``, or, if ``auto``, the one :func:`decide_face_rule`
    finds for these frames (recorded in each frame's ``face_rule``).
    """
    cfg = config or NormalsConfig()
    out = [frame_normals(m, meta, config=cfg, face_rule="none") for m in measurements]
    out.sort(key=lambda f: (f.t, f.frame))
    if cfg.face_cue:
        rule = cfg.face_rule
        if rule == "auto":
            rule, why = decide_face_rule(out, cfg)
            log.debug("normals: face rule %s: %s", rule, why)
        out = [apply_face_rule(f, rule) for f in out]
    n_c = sum(f.has_candidates for f in out)
    log.debug("normals: %d of %d frames have candidates", n_c, len(out))
    return out

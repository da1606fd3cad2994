"""Per frame: the four Lemma-1 candidate normals, their allowed subset and their uncertainty.

Conventions (docs/conventions.md §1): image (u, v) px, u right, v down; camera frame X = +u,
Y = −v, Z toward the viewer; ellipse angle θ ∈ [0, π) of the major axis from +u toward +v. N is
the unit normal of the *heads* face. Candidate rows are in the order of
:data:`coinvision.geometry.disk_normals.SIGN_PATTERNS`: (σ₁, σ₂) = (+,+), (−,+), (+,−), (−,−)
of N = (σ₁·sin β·m̂_X, σ₁·sin β·m̂_Y, σ₂·cos β), m̂ = (sin θ, cos θ, 0)
(docs/conventions.md §2).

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
    view is open enough that the disk would be (b/a ≥ ``face_cue_min_ratio``) ⇒ N_Z < 0; a
    marker without the disk in such a view contradicts itself: no cue.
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
from collections.abc import Callable, Sequence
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
    "normals_for_frames",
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
        b/a thresholds for the ``face_on`` / ``edge_on`` flags (docs/conventions.md §2).
    default_se_ratio, default_se_theta : float
        Standard errors of b/a and θ (rad) used where a fit's covariance is missing or invalid.
    se_floor : float
        Angular standard error floor, rad, added in quadrature (model error of the ellipse).
    se_max : float
        Cap on the angular standard errors, rad (face-on frames have ill-defined tilt).
    rim_track_frames : int
        A frame whose normal comes from the rim silhouette alone (no trusted painted disk, no
        mid-plane fit: mostly near edge-on) takes its semi-major axis ρ·s from the track: the
        median of this many nearest frames (in time) whose disk or mid-plane ellipse gives
        ρ·s directly (0: the silhouette's own a). Near edge-on the silhouette is a
        rounded bar, and an ellipse fitted to it overshoots a by 20–150 %: β then errs by
        1–2°, where the fit's covariance claims 0.05°. The silhouette's b is corrected by its
        median offset from the mid-plane's prediction on the frames that have both, and that
        offset's spread is added to its error (:func:`_silhouette_calibration`; the painted
        disk stands in for the mid-plane where that was not fitted).
    silhouette_excess_min : float
        Where the normals from the silhouette's mid-plane ellipse differ from the painted
        disk's by more than both fits' errors, frame by frame, that excess (rad, per
        direction, :func:`_silhouette_spread`) is added in quadrature to the errors of every
        frame whose normal comes from the silhouette, if it exceeds this. Off by default
        (∞). The disk's own fits err by up to ~0.1° beyond their covariance on plain renders
        (the excess there: 0.05–0.09°), so 0.2° is the least worth trying; at 0.2°, on issue
        13's combined scenes (a cast shadow turns the silhouettes by 1–3°) it brought 5 of 20
        tosses closer (seed 14: 0.0079 → 0.0009 rad) and 3 farther (seed 6: 0.0005 → 0.0059,
        not covered: with the silhouettes weighed down ψ rests on a few arcs of disk frames
        that share their own error), and on seeds 100–109 it made 3 farther, 2 closer.
    silhouette_systematic_px : float
        A displacement δ of the silhouette's outline, px, that its fit's point noise does
        not see (the coin's side band lit or shaded, the edge profile's response). Near
        face-on the mid-plane ellipse's axes differ by a − b = a·(1 − cos β), a fraction of
        a pixel, and such a displacement turns the ellipse fitted to the un-thickened
        outline, and the normal with it, by about δ/(a − b); its part beyond the
        well-conditioned view's, δ·cos β/(a·(1 − cos β)), is added in quadrature to the
        tilt and azimuth errors of every normal from a mid-plane or silhouette ellipse (0
        edge-on, dominant within ~30° of face-on). The 0.02 px default is measured: on the
        scenes study's 20 plain renders (60–120 px coins) it makes the root mean square
        of these frames' errors over their stated errors 0.9–1.2 in tilt and 0.8–1.5 in
        azimuth in every 5–15° band of tilt from 5° to 90° (without it: 1.2 edge-on rising to
        14–17 within 10° of face-on, where such frames were dropped as outliers). 0 turns
        it off.
    size_track_frames, outline_size_tolerance : int, float
        The coin's size in the image, ρ·s (px), tracked frame by frame: the median over the
        ``size_track_frames`` nearest frames (in time) of the painted disks' a /
        inner_disk_ratio and the mid-plane ellipses' a. A mid-plane ellipse whose a differs
        from it by more than ``outline_size_tolerance`` (relative) was fitted to an outline
        that is not the coin's alone (a cast shadow or the hand joined to it, motion blur):
        its normal is not used (flag ``outline_size``). The painted disk is checked against
        the tracked size, where there is one, rather than against the frame's own outline
        (a shadow that enlarged the outline made the disk look too small). On issue 13's
        scenes the mid-plane a of whole frames stays within 2 % of the disks' (1 % larger on
        average), and outlines joined by the shadow were 6–48 % larger (shadow seed 19:
        their normals 1–4° off, and ψ 0.11 off when they were kept). 0 frames: no check.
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
    rim_track_frames: int = 6
    silhouette_excess_min: float = math.inf
    silhouette_systematic_px: float = 0.02
    size_track_frames: int = 9
    outline_size_tolerance: float = 0.04

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"NormalsConfig.source must be one of {SOURCES}, got {self.source!r}")
        if self.face_rule not in FACE_RULES:
            raise ValueError(f"NormalsConfig.face_rule must be one of {FACE_RULES}, "
                             f"got {self.face_rule!r}")
        if not (self.se_floor >= 0 and self.se_max > 0 and self.tilt_cue_z > 0
                and self.rim_track_frames >= 0 and self.silhouette_excess_min >= 0
                and self.silhouette_systematic_px >= 0 and self.size_track_frames >= 0
                and self.outline_size_tolerance > 0):
            raise ValueError(f"invalid NormalsConfig: {self}")

    def under_pinhole(self) -> NormalsConfig:
        """This configuration for normals that a pinhole camera's poses replace: the
        outline's systematic term off, since the perspective stage's ``rim_floor_px``
        carries that error through the pose's geometry."""
        return replace(self, silhouette_systematic_px=0.0)


@dataclass(frozen=True)
class FrameNormals:
    """One frame's candidate normals (camera frame, docs/conventions.md §1–2).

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
        ``tilt_cue`` (which cues fixed signs), ``inner_rejected`` (inner fit not trusted),
        ``outline_size`` (the mid-plane ellipse off the coin's tracked size: no candidates).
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
    beta, deriv = _rim_tilt_array(np.array([float(axis_ratio)]), float(thickness_ratio_half))
    return float(beta[0]), float(deriv[0])


def _elementwise(f: Callable[..., float], x: np.ndarray, y: np.ndarray | float | None = None
                 ) -> np.ndarray:
    """``f`` (a :mod:`math` function) of each element (and of ``y``'s, or the scalar ``y``).

    The transcendental steps take the C library's scalar results, as a frame-by-frame
    computation does (NumPy's vectorised sin/cos/arccos may differ in the last bit); on
    ~100 frames this costs a few µs.
    """
    xs = x.tolist()
    if y is None:
        return np.array([f(a) for a in xs], dtype=float)
    if np.ndim(y) == 0:
        yy = float(y)  # type: ignore[arg-type]
        return np.array([f(a, yy) for a in xs], dtype=float)
    return np.array([f(a, b) for a, b in zip(xs, np.asarray(y).tolist())], dtype=float)


def _rim_tilt_array(axis_ratio: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rim_tilt` of an array of ratios: (β, dβ/d(b/a)), rad."""
    r = math.hypot(1.0, k)
    x = np.clip(np.asarray(axis_ratio, dtype=float) / r, -1.0, 1.0)
    beta = np.minimum(math.atan(k) + _elementwise(math.acos, x), math.pi / 2)
    sin_arg = np.sqrt(np.maximum(0.0, 1.0 - x * x))
    with np.errstate(divide="ignore"):
        deriv = np.where(sin_arg > 0, -1.0 / (r * sin_arg), -math.inf)
    return beta, deriv


_NAN55 = np.full((5, 5), np.nan)
_NAN6 = (math.nan,) * 6
_DEFAULT_CENTRE_VAR = 0.05 ** 2
_S12 = SIGN_PATTERNS[:, 0] * SIGN_PATTERNS[:, 1]  # σ₁σ₂ of each candidate row
# extra flags of a frame, as bits of one code per frame
_BITS = (("inner_rejected", 1), ("face_on", 2), ("edge_on", 4), ("tilt_cue", 8),
         ("face_cue", 16), ("outline_size", 64))
_HAS_BIT = 32  # the frame has candidates: a measurement's own "face_cue" flag is dropped


def _cov55(fit: object) -> np.ndarray:
    cov = getattr(fit, "cov", None)
    if cov is None:
        return _NAN55
    if type(cov) is not np.ndarray:
        cov = np.asarray(cov, dtype=float)
    return cov if cov.shape == (5, 5) else _NAN55


def _ratio_se_array(fits: np.ndarray, cov: np.ndarray, default_c: float, default_t: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`ratio_se_from_fit` of k fits (``fits`` (k, 6): cx, cy, a, b, θ, rms; ``cov``
    (k, 5, 5), NaN where missing), with the defaults where unavailable."""
    a, b = fits[:, 2], fits[:, 3]
    # EllipseFit.se_axis_ratio / se_theta: grad·cov[2:4, 2:4]·grad, grad = (−b/a², 1/a)
    # (by stacked matmul, which rounds as the one-fit products do)
    grad = np.stack((-b / (a * a), 1.0 / a), axis=1)
    var_p = _quad(grad, cov[:, 2:4, 2:4])
    se_c_p = np.sqrt(np.maximum(var_p, 0.0))
    se_t_p = np.sqrt(np.maximum(cov[:, 4, 4], 0.0))
    ok_p = np.isfinite(se_c_p) & np.isfinite(se_t_p) & (se_c_p >= 0) & (se_t_p >= 0)
    # otherwise the delta method on the whole (finite) covariance
    c = b / a
    var_c = (cov[:, 3, 3] - 2 * c * cov[:, 2, 3] + c * c * cov[:, 2, 2]) / (a * a)
    var_t = cov[:, 4, 4]
    ok_c = np.isfinite(cov).all(axis=(1, 2)) & (var_c >= 0) & (var_t >= 0)
    se_c = np.where(ok_p, se_c_p, np.where(ok_c, np.sqrt(np.abs(var_c)), default_c))
    se_t = np.where(ok_p, se_t_p, np.where(ok_c, np.sqrt(np.abs(var_t)), default_t))
    return se_c, se_t


def _quad(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """xₖᵀ·Mₖ·xₖ of (k, 2) vectors and (k, 2, 2) matrices."""
    return np.matmul(np.matmul(x[:, None, :], m), x[:, :, None])[:, 0, 0]


def _centre_cov_array(cov: np.ndarray) -> np.ndarray:
    """(k, 2, 2) centre covariances, the default (0.05 px)² · I where not finite."""
    c2 = cov[:, :2, :2]
    ok = np.isfinite(c2).all(axis=(1, 2))
    return np.where(ok[:, None, None], c2, np.eye(2) * _DEFAULT_CENTRE_VAR)


def _face_signs(rule: str, marker_seen: np.ndarray, disk_seen: np.ndarray) -> np.ndarray:
    """Raw face sign (+1, −1, 0) per frame under ``rule``; ``disk_seen`` coded 1 / 0 / −1
    (True / False / None).

    Under ``heads`` the marker lies on the painted face, beside its disk: a marker found where
    the view is open and yet no disk is seen contradicts itself (on textured footage the grey
    band of the rim, seen beside a black unpainted face, passes for a marker), so that frame
    has no face cue."""
    if rule == "heads":
        return np.where(disk_seen == 1, 1,
                        np.where(disk_seen == 0, np.where(marker_seen, 0, -1),
                                 np.where(marker_seen, 1, 0)))
    if rule == "marker":
        return np.where(marker_seen, 1, 0)
    return np.zeros(len(marker_seen), dtype=int)


def _apply_face_array(sign: np.ndarray, cand_z: np.ndarray, allowed_no_face: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The face sign on k frames' candidates (``cand_z`` (k, 4): their N_Z): the allowed rows
    (k, 4) and the sign applied (0 where it leaves no row, or the frame is exactly edge-on)."""
    face_ok = cand_z * sign[:, None] >= 0
    both = allowed_no_face & face_ok
    use = (sign != 0) & (np.abs(cand_z[:, 0]) > 1e-9) & both.any(axis=1)
    allowed = np.where(use[:, None], both, allowed_no_face)
    allowed[~allowed.any(axis=1)] = True  # contradictory cues: trust none
    return allowed, np.where(use, sign, 0)


def _check_rule(rule: str) -> None:
    if rule not in FACE_RULES[1:]:
        raise ValueError(f"face rule must be one of {FACE_RULES[1:]}, got {rule!r}")


def _rule_from_counts(n_yes: int, n_no: int, n_marker: int, cfg: NormalsConfig
                      ) -> tuple[str, str]:
    k = cfg.face_rule_min_frames
    counts = f"{n_yes} open frames with the disk, {n_no} without, {n_marker} with the marker"
    if n_no >= max(k, cfg.face_rule_min_fraction * (n_yes + n_no)):
        return "heads", f"one face painted ({counts})"
    if n_marker >= k:
        return "marker", f"the disk does not tell the faces apart; marker only ({counts})"
    return "none", f"no face cue ({counts})"


def normals_for_frames(measurements: Sequence[FrameMeasurement], meta: TossMeta | None = None,
                       *, config: NormalsConfig | None = None,
                       face_rule: str | None = None) -> list[FrameNormals]:
    """The candidate normals of many frames at once, in the order given (module docstring).

    The one implementation behind :func:`frame_normals` (one frame) and
    :func:`normals_for_toss` (sorted by time): the ellipses are gathered into arrays and the
    Lemma-1 candidates, standard errors and cues of all frames are computed together, in
    named steps: gather the ellipses (:func:`_gather`), choose each frame's ellipse
    (:func:`_choose_ellipse`), its candidates and errors (:func:`_tilts_and_errors`), the
    face and tilt evidence (:func:`_cues`), the face rule, then one
    :class:`FrameNormals` per frame (:func:`_frame_results`).

    Parameters
    ----------
    measurements : sequence of FrameMeasurement
        The frames' ellipses (the convention of docs/conventions.md §1) and face evidence.
    meta : TossMeta, optional
        Coin dimensions (ρ, h) and inner_disk_ratio; default: US half dollar, ratio 0.5.
    config : NormalsConfig, optional, keyword-only
    face_rule : {"heads", "marker", "none"}, optional, keyword-only
        Face rule for every frame; default: ``"none"`` if ``config.face_cue`` is off, else
        ``config.face_rule``, and if that is ``auto``, the one :func:`decide_face_rule` finds
        for these frames.

    Returns
    -------
    list of FrameNormals
        One per measurement, same order; ``source == "none"`` where a frame is unusable.
    """
    cfg = config or NormalsConfig()
    meta = meta or TossMeta()
    if face_rule is None and not cfg.face_cue:
        face_rule = "none"
    elif face_rule is None and cfg.face_rule != "auto":
        face_rule = cfg.face_rule
    if face_rule is not None:
        _check_rule(face_rule)
    ms = list(measurements)
    if not ms:
        return []
    g = _gather(ms)
    ch = _choose_ellipse(g, cfg, meta)
    te = _tilts_and_errors(g, ch, cfg, meta)
    cue = _cues(g, ch, te, cfg, meta)
    if face_rule is None:
        n_yes, n_no = int(np.sum(cue.disk_seen == 1)), int(np.sum(cue.disk_seen == 0))
        face_rule, why = _rule_from_counts(n_yes, n_no, int(np.sum(g.marker[ch.idx])), cfg)
        log.debug("normals: face rule %s: %s", face_rule, why)
    allowed, face_sign = _apply_face_array(
        _face_signs(face_rule, g.marker[ch.idx], cue.disk_seen), te.cands[:, :, 2],
        cue.allowed_no_face)
    return _frame_results(ms, g, ch, te, cue, allowed, face_sign, face_rule)


@dataclass(frozen=True)
class _Gathered:
    """The ellipses of n frames as arrays: rim, inner, mid (n, 6) = (cx, cy, a, b, θ, rms)
    with their (n, 5, 5) covariances and presence, and the frames' evidence bits."""

    rim: np.ndarray
    inner: np.ndarray
    mid: np.ndarray
    covs: tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]
    rim_p: np.ndarray
    inner_p: np.ndarray
    mid_p: np.ndarray
    usable: np.ndarray
    inner_none: np.ndarray
    hv_false: np.ndarray
    marker: np.ndarray
    odd: list[tuple[int, int, object]]  # fits that are not EllipseFit (duck-typed)
    t: np.ndarray


def _gather(ms: list[FrameMeasurement]) -> _Gathered:
    """Step 1: every frame's three fits (rim, inner disk, mid-plane) and evidence, as arrays."""
    n = len(ms)
    vals: list[float] = []
    covs: tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]] = ([], [], [])
    bits: list[bool] = []  # per frame: 3 fits present, usable, inner None, no disk, marker
    odd: list[tuple[int, int, object]] = []
    for i, m in enumerate(ms):
        for j, fit in enumerate((m.rim, m.inner, m.rim_mid)):
            if fit is not None and fit:
                e = fit.ellipse
                vals.extend((e.cx, e.cy, e.a, e.b, e.theta, fit.rms))
                cov = getattr(fit, "cov", None)
                covs[j].append(cov if type(cov) is np.ndarray and cov.shape == (5, 5)
                               else _cov55(fit))
                bits.append(True)
                if type(fit) is not EllipseFit:
                    odd.append((i, j, fit))
            else:
                vals.extend(_NAN6)
                covs[j].append(_NAN55)
                bits.append(False)
        bits.extend((m.usable, m.inner is None,
                     m.heads_visible is False or "inner_missing" in m.flags,
                     m.marker_uv is not None))
    v = np.array(vals, dtype=float).reshape(n, 3, 6)
    b = np.array(bits, dtype=bool).reshape(n, 7)
    return _Gathered(rim=v[:, 0], inner=v[:, 1], mid=v[:, 2], covs=covs, rim_p=b[:, 0],
                     inner_p=b[:, 1], mid_p=b[:, 2], usable=b[:, 3], inner_none=b[:, 4],
                     hv_false=b[:, 5], marker=b[:, 6], odd=odd,
                     t=np.array([float(m.t) for m in ms], dtype=float))


@dataclass(frozen=True)
class _Chosen:
    """Which ellipse carries each frame's normal: per frame (n,) ``inner_ok``, ``rim_ok``,
    ``mid_ok``, ``rejected`` (an inner fit not trusted); ``idx`` the frames with candidates,
    and on those (k,) ``i_ok``, ``r_ok``, ``use_mid``, ``use_rim``."""

    inner_ok: np.ndarray
    rim_ok: np.ndarray
    mid_ok: np.ndarray
    rejected: np.ndarray
    idx: np.ndarray
    i_ok: np.ndarray
    r_ok: np.ndarray
    use_mid: np.ndarray
    use_rim: np.ndarray
    oversize: np.ndarray


def _median_of_nearest(t: np.ndarray, t_ref: np.ndarray, v_ref: np.ndarray, k: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """At each time ``t``: the median of ``v_ref`` over the ``k`` nearest ``t_ref``, and
    1.4826·MAD/√k as its standard error; NaN where fewer than 3 values or ``k`` = 0."""
    out = np.full(len(t), math.nan)
    if k == 0 or len(v_ref) < 3 or len(t) == 0:
        return out, out.copy()
    k = min(k, len(v_ref))
    near = np.argsort(np.abs(t[:, None] - t_ref[None, :]), axis=1, kind="stable")[:, :k]
    vals = v_ref[near]                          # (len(t), k)
    med = np.median(vals, axis=1)
    return med, 1.4826 * np.median(np.abs(vals - med[:, None]), axis=1) / math.sqrt(k)


def _tracked_size(g: _Gathered, inner_fit: np.ndarray, mid_ok: np.ndarray, meta: TossMeta,
                  k: int) -> np.ndarray:
    """ρ·s per frame (n,), px: the median of the ``k`` nearest frames' (in time) sizes from
    the painted disk (a / inner_disk_ratio, where ``inner_fit``) and the mid-plane ellipse
    (a, where ``mid_ok``); NaN where fewer than 3 frames give one, or ``k`` = 0."""
    t_ref = np.concatenate((g.t[inner_fit], g.t[mid_ok]))
    v_ref = np.concatenate((g.inner[inner_fit, 2] / meta.inner_disk_ratio, g.mid[mid_ok, 2]))
    return _median_of_nearest(g.t, t_ref, v_ref, k)[0]


def _choose_ellipse(g: _Gathered, cfg: NormalsConfig, meta: TossMeta) -> _Chosen:
    """Step 2: the painted disk where fitted and consistent with the rim (size, centre),
    else the mid-plane ellipse (thickness modelled), else the rim silhouette."""
    n = len(g.rim)
    rim, inner = g.rim, g.inner
    radius_mm = meta.coin_diameter_mm / 2.0
    half_h = 0.5 * meta.coin_thickness_mm
    with np.errstate(invalid="ignore"):
        rim_ok = g.usable & g.rim_p & (rim[:, 2] > 0)
        mid_ok = g.mid_p & (g.mid[:, 2] > 0)
        if cfg.source in ("auto", "inner"):
            ia = inner[:, 2]
            inner_ok = (g.inner_p & (ia >= cfg.inner_min_a_px) & (inner[:, 3] > 0)
                        & (inner[:, 5] <= cfg.inner_max_rms_px))
            size = _tracked_size(g, inner_ok, mid_ok, meta, cfg.size_track_frames)
            # the disk against the tracked size where there is one, else the frame's outline
            expect_a = meta.inner_disk_ratio * np.where(np.isfinite(size), size, rim[:, 2])
            max_off = half_h * (rim[:, 2] / radius_mm) + 3.0 + 0.1 * rim[:, 2]
            off_c = np.hypot(inner[:, 0] - rim[:, 0], inner[:, 1] - rim[:, 1])
            inner_ok &= ~(g.rim_p & ((np.abs(ia - expect_a) > cfg.inner_size_tolerance
                                      * expect_a) | (off_c > max_off)))
        else:
            inner_ok = np.zeros(n, dtype=bool)
            size = _tracked_size(g, inner_ok, mid_ok, meta, cfg.size_track_frames)
        # a mid-plane ellipse off the tracked size: its outline is not the coin's alone, and
        # neither the mid-plane nor the silhouette gives the frame's normal
        off_size = mid_ok & cfg.model_thickness & (
            np.abs(g.mid[:, 2] / size - 1.0) > cfg.outline_size_tolerance)
        mid_ok &= ~off_size
        oversize = off_size & ~inner_ok
    rejected = g.inner_p & ~inner_ok if cfg.source != "rim" else np.zeros(n, dtype=bool)
    has = inner_ok if cfg.source == "inner" else inner_ok | (rim_ok & ~oversize)
    idx = np.flatnonzero(has)
    i_ok, m_ok = inner_ok[idx], mid_ok[idx]
    use_mid = ~i_ok & m_ok & cfg.model_thickness
    return _Chosen(inner_ok=inner_ok, rim_ok=rim_ok, mid_ok=mid_ok, rejected=rejected, idx=idx,
                   i_ok=i_ok, r_ok=rim_ok[idx], use_mid=use_mid, use_rim=~i_ok & ~use_mid,
                   oversize=oversize)


def _track_semi_major(g: _Gathered, ch: _Chosen, meta: TossMeta, k: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """On the frames with candidates (``ch.idx``): ρ·s (px) from the track, and its standard
    error, NaN where fewer than 3 frames give it.

    ρ·s is the mid-plane ellipse's a, or the trusted painted disk's a / inner_disk_ratio; each
    frame takes the median over the ``k`` nearest such frames in time (the scale changes
    slowly with the coin's distance) and 1.4826·MAD/√k as its standard error."""
    ref = np.where(ch.mid_ok, g.mid[:, 2],
                   np.where(ch.inner_ok, g.inner[:, 2] / meta.inner_disk_ratio, math.nan))
    have = np.flatnonzero(np.isfinite(ref) & (ref > 0))
    return _median_of_nearest(g.t[ch.idx], g.t[have], ref[have], k)


def _silhouette_calibration(g: _Gathered, ch: _Chosen, meta: TossMeta) -> tuple[float, float]:
    """The rim silhouette's b against the prediction from the plane ellipse of the same frame,
    px: (median offset, 1.4826·MAD), over the frames that have both (0, 0 with fewer than 5).

    A cylinder of radius ρ and thickness h seen at tilt β has the silhouette's minor semi-axis
    ρ·s·cos β + (h/2)·s·sin β (module docstring). The plane ellipse gives ρ·s and cos β: the
    mid-plane fit (a, b/a), else the trusted painted disk (a / inner_disk_ratio, b/a). The
    measured silhouette sits a fraction of a pixel off that prediction, the same on every
    frame of a toss (its outline is no ellipse; its edge is found at the half level of a
    blurred step, which a defocus, a shadow or a glossy rim shifts), where the face's own
    ellipse is not."""
    mid = ch.mid_ok & (g.mid[:, 2] > 0)
    disk = ch.inner_ok & ~mid
    both = g.usable & g.rim_p & (mid | disk)
    if np.count_nonzero(both) < 5:
        return 0.0, 0.0
    rho_s = np.where(mid, g.mid[:, 2], g.inner[:, 2] / meta.inner_disk_ratio)[both]
    cos_b = np.clip(np.where(mid, g.mid[:, 3] / g.mid[:, 2],
                             g.inner[:, 3] / g.inner[:, 2])[both], 0.0, 1.0)
    pred = rho_s * cos_b + 0.5 * meta.coin_thickness_mm * (rho_s / (meta.coin_diameter_mm / 2.0)) \
        * np.sqrt(1.0 - cos_b * cos_b)
    r = g.rim[both, 3] - pred
    med = float(np.median(r))
    return med, 1.4826 * float(np.median(np.abs(r - med)))


def _silhouette_spread(g: _Gathered, ch: _Chosen, cfg: NormalsConfig) -> float:
    """The angular error (rad, per direction) of a normal from the silhouette's mid-plane
    ellipse beyond what its fit claims, from the frames where the trusted painted disk is
    seen too (0 with fewer than 5 such frames, or none in excess).

    The disk lies on the face and its edge is a painted step; the silhouette's edge is where
    a cast shadow, a glossy or defocused rim shift it, which its own fit's covariance does not
    see (a shadow beside the coin turned the silhouettes of issue 13's combined scenes by
    1–3°, where the disk was right to 0.2°). Per frame the two normals' difference
    d² = Δβ² + (sin β·Δθ)² is χ² with 2 degrees of freedom times the variance per direction:
    its median / (2 ln 2), less the two fits' own variances, is the excess."""
    both = ch.inner_ok & ch.mid_ok & g.usable & (g.mid[:, 2] > 0)
    if np.count_nonzero(both) < 5:
        return 0.0
    fi, fm = g.inner[both], g.mid[both]
    ci = np.clip(fi[:, 3] / fi[:, 2], 0.0, 1.0)
    cm = np.clip(fm[:, 3] / fm[:, 2], 0.0, 1.0)
    bi, bm = np.arccos(ci), np.arccos(cm)
    dth = (fm[:, 4] - fi[:, 4] + math.pi / 2) % math.pi - math.pi / 2
    d2 = (bm - bi) ** 2 + (np.sin(bi) * dth) ** 2
    cov_i = np.array(g.covs[1], dtype=float)[both]
    cov_m = np.array(g.covs[2], dtype=float)[both]
    own = []
    for fit, cov, c in ((fi, cov_i, ci), (fm, cov_m, cm)):
        se_c, se_t = _ratio_se_array(fit, cov, cfg.default_se_ratio, cfg.default_se_theta)
        sin_b = np.sqrt(np.maximum(1.0 - c * c, 1e-12))
        own.append(np.minimum(se_c / sin_b, cfg.se_max) ** 2 + (sin_b * se_t) ** 2)
    excess = float(np.median(d2)) / (2.0 * math.log(2.0)) - 0.5 * float(np.median(own[0] + own[1]))
    return math.sqrt(excess) if excess > 0 else 0.0


def _widen(se_tilt: np.ndarray, se_az: np.ndarray, extra: np.ndarray | float,
           where: np.ndarray, cap: float) -> tuple[np.ndarray, np.ndarray]:
    """Both errors with ``extra`` (rad) added in quadrature ``where`` (capped at ``cap``)."""
    return (np.where(where, np.minimum(np.hypot(se_tilt, extra), cap), se_tilt),
            np.where(where, np.minimum(np.hypot(se_az, extra), cap), se_az))


@dataclass(frozen=True)
class _Tilts:
    """On the frames with candidates (k,): the tilt β, θ, sin β, cos β, the angular standard
    errors (rad) ``se``, ``se_tilt``, ``se_az``, the (k, 4, 3) candidates and the chosen and
    the rim's and the inner disk's (k, 5, 5) covariances."""

    beta: np.ndarray
    theta: np.ndarray
    sin_b: np.ndarray
    cos_b: np.ndarray
    se: np.ndarray
    se_tilt: np.ndarray
    se_az: np.ndarray
    cands: np.ndarray
    cov_r: np.ndarray
    cov_i: np.ndarray


def _tilts_and_errors(g: _Gathered, ch: _Chosen, cfg: NormalsConfig, meta: TossMeta
                      ) -> _Tilts:
    """Step 3: β from the chosen ellipse's b/a (cos β for the disk or the mid-plane, the
    thick-rim relation for the silhouette), the delta-method errors, the four candidates."""
    idx, i_ok, use_mid, use_rim = ch.idx, ch.i_ok, ch.use_mid, ch.use_rim
    k_n = len(idx)
    radius_mm = meta.coin_diameter_mm / 2.0
    half_h = 0.5 * meta.coin_thickness_mm
    fits = np.where(i_ok[:, None], g.inner[idx],
                    np.where(use_mid[:, None], g.mid[idx], g.rim[idx]))
    cov_r = np.array(g.covs[0], dtype=float)[idx]
    cov_i = np.array(g.covs[1], dtype=float)[idx]
    cov_f = np.where(i_ok[:, None, None], cov_i,
                     np.where(use_mid[:, None, None], np.array(g.covs[2], dtype=float)[idx],
                              cov_r))
    track = np.zeros(k_n, dtype=bool)
    if cfg.model_thickness and cfg.rim_track_frames > 0 and np.any(use_rim):
        a_ref, se_ref = _track_semi_major(g, ch, meta, cfg.rim_track_frames)
        track = use_rim & np.isfinite(a_ref)
        if np.any(track):
            bias, sd_b = _silhouette_calibration(g, ch, meta)
            fits = fits.copy()
            fits[track, 2] = a_ref[track]
            fits[track, 3] -= bias
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        c = np.clip(fits[:, 3] / fits[:, 2], 0.0, 1.0)
        beta = _elementwise(math.acos, c)  # the disk (or mid-plane): b/a = cos β
        dbeta_r = np.zeros(k_n)
        k_half = half_h / radius_mm if cfg.model_thickness else 0.0   # h/(2ρ)
        if np.any(use_rim):  # the silhouette: b/a = cos β + k·sin β
            beta_r, dbeta_r = _rim_tilt_array(c, k_half)
            beta = np.where(use_rim, beta_r, beta)
        theta = fits[:, 4]
        se_c, se_th = _ratio_se_array(fits, cov_f, cfg.default_se_ratio, cfg.default_se_theta)
        for i, j, fit in g.odd:  # duck-typed fits: their own se_axis_ratio / se_theta or cov
            pos = int(np.searchsorted(idx, i))
            if pos < k_n and idx[pos] == i and (j == 1) == i_ok[pos] and \
                    (j == 2) == use_mid[pos]:
                ses = ratio_se_from_fit(fit)  # type: ignore[arg-type]
                se_c[pos], se_th[pos] = (ses if ses is not None
                                         else (cfg.default_se_ratio, cfg.default_se_theta))
        if np.any(track):  # b/a_ref: b's own variance, the calibration's spread, a_ref's
            var_b = cov_r[track, 3, 3]
            var_b = np.where(np.isfinite(var_b) & (var_b >= 0), var_b,
                             (cfg.default_se_ratio * fits[track, 2]) ** 2)
            se_c[track] = np.sqrt(var_b + sd_b ** 2 + (c[track] * se_ref[track]) ** 2) \
                / fits[track, 2]
        sin_b, cos_b = _elementwise(math.sin, beta), _elementwise(math.cos, beta)
        dbeta = np.where(use_rim, dbeta_r, np.where(sin_b > 0, -1.0 / sin_b, -math.inf))
        se_tilt = np.where(np.isfinite(dbeta), np.abs(dbeta) * se_c, math.inf)
        se_tilt = np.minimum(_elementwise(math.hypot, se_tilt, cfg.se_floor), cfg.se_max)
        se_az = np.minimum(_elementwise(math.hypot, sin_b * se_th, cfg.se_floor), cfg.se_max)
        if cfg.silhouette_systematic_px > 0 and np.any(~i_ok):
            # the silhouette's outline displaced by δ beyond its point noise turns the normal
            # by δ/(a − b); the part beyond the edge-on view's: δ·cos β/(a − b)
            a_b = fits[:, 2] * (1.0 - cos_b)
            sys_ = np.where(a_b > 0, cfg.silhouette_systematic_px * cos_b / a_b, math.inf)
            se_tilt, se_az = _widen(se_tilt, se_az, sys_, ~i_ok, cfg.se_max)
        if np.any(~i_ok) and k_half > 0:
            # the fold of b/a = cos β + k·sin β: every β in [0, 2·atan k] images with b/a ≥ 1
            # (the silhouette's axes swap, θ turns by 90°), so a silhouette within noise of
            # b/a = 1/√(1 + k²) leaves the normal anywhere within ≈ β of the line of sight
            # (up to 2·atan k ≈ 8° for the half dollar): not the delta method's ~1°. The
            # mid-plane ellipse is un-thickened from that same silhouette: it is in the fold
            # with it, anywhere up to 2·atan k
            sil = g.rim[idx]
            with np.errstate(invalid="ignore", divide="ignore"):
                c_sil = np.clip(sil[:, 3] / sil[:, 2], 0.0, 1.0)
                se_sil = np.hypot(_ratio_se_array(sil, cov_r, cfg.default_se_ratio,
                                                  cfg.default_se_theta)[0],
                                  cfg.silhouette_systematic_px / sil[:, 2])
            edge = 1.0 / math.hypot(1.0, k_half)
            fold = (use_rim & (c >= edge - 3.0 * se_c)) | (use_mid & (c_sil >= edge - 3.0 * se_sil))
            reach = np.where(use_mid, np.maximum(beta, 2.0 * math.atan(k_half)), beta)
            spread = np.minimum(reach / math.sqrt(3.0), cfg.se_max)
            se_tilt = np.where(fold, np.maximum(se_tilt, spread), se_tilt)
            se_az = np.where(fold, np.maximum(se_az, spread), se_az)
        # the silhouette's error beyond its fit's, seen against the disk (off by default: ∞)
        if math.isfinite(cfg.silhouette_excess_min) and np.any(~i_ok):
            sd = _silhouette_spread(g, ch, cfg)
            if sd > cfg.silhouette_excess_min:
                se_tilt, se_az = _widen(se_tilt, se_az, sd, ~i_ok, cfg.se_max)
        se = _elementwise(math.hypot, se_tilt, se_az)
        cands = (normal_candidates_array(cos_b, theta) if k_n
                 else np.empty((0, 4, 3)))
    return _Tilts(beta=beta, theta=theta, sin_b=sin_b, cos_b=cos_b, se=se, se_tilt=se_tilt,
                  se_az=se_az, cands=cands, cov_r=cov_r, cov_i=cov_i)


@dataclass(frozen=True)
class _Cues:
    """On the frames with candidates (k,): the ``face_on``/``edge_on`` flags, ``disk_seen``
    (1 seen, 0 missing where it would be seen, −1 unknown), the px/mm ``scale``, the tilt
    cue's ``z_off`` and ``tilt_cue``, and ``allowed_no_face`` (k, 4)."""

    face_on: np.ndarray
    edge_on: np.ndarray
    disk_seen: np.ndarray
    scale: np.ndarray
    z_off: np.ndarray
    tilt_cue: np.ndarray
    allowed_no_face: np.ndarray


def _cues(g: _Gathered, ch: _Chosen, te: _Tilts, cfg: NormalsConfig, meta: TossMeta) -> _Cues:
    """Step 4: the degenerate-view flags, the painted disk's face evidence and the thickness
    parallax tilt cue (the disk's centre offset from the rim's along the image of m̂)."""
    idx, i_ok, r_ok = ch.idx, ch.i_ok, ch.r_ok
    k_n = len(idx)
    rim, inner = g.rim, g.inner
    radius_mm = meta.coin_diameter_mm / 2.0
    half_h = 0.5 * meta.coin_thickness_mm
    cos_b, sin_b, theta = te.cos_b, te.sin_b, te.theta
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        face_on = cos_b > cfg.face_on_ratio
        edge_on = cos_b < cfg.edge_on_ratio
        disk_seen = np.where(i_ok, 1, np.where(g.inner_none[idx] & g.hv_false[idx]
                                               & (cos_b >= cfg.face_cue_min_ratio) & ~edge_on,
                                               0, -1))
        ra = np.where(ch.mid_ok[idx], g.mid[idx, 2], rim[idx, 2])
        scale = np.where(r_ok, ra / radius_mm,
                         np.where(i_ok, inner[idx, 2] / (meta.inner_disk_ratio * radius_mm),
                                  math.nan))
        both = i_ok & r_ok
        dx, dy = _elementwise(math.sin, theta), -_elementwise(math.cos, theta)
        d_img = np.stack((dx, dy), axis=1)  # image of m̂
        off = inner[idx, :2] - rim[idx, :2]
        proj = np.matmul(off[:, None, :], d_img[:, :, None])[:, 0, 0]
        var = _quad(d_img, _centre_cov_array(te.cov_i) + _centre_cov_array(te.cov_r))
        se_proj = np.sqrt(np.maximum(var, 1e-12))
        z_off = np.where(both, proj / se_proj, math.nan)
        expect = half_h * scale * sin_b
        tilt_cue = both & (np.abs(z_off) >= cfg.tilt_cue_z) if cfg.tilt_cue \
            else np.zeros(k_n, dtype=bool)
        tilt_cue &= ((np.abs(proj) >= cfg.tilt_cue_min_fraction * expect)
                     & (np.abs(np.abs(proj) - expect)
                        <= cfg.tilt_cue_tolerance * expect + 3 * se_proj))
    allowed_no_face = np.ones((k_n, 4), dtype=bool)
    s12 = np.where(proj > 0, 1.0, -1.0)
    allowed_no_face[tilt_cue] = (_S12[None, :] == s12[:, None])[tilt_cue]
    return _Cues(face_on=face_on, edge_on=edge_on, disk_seen=disk_seen, scale=scale,
                 z_off=z_off, tilt_cue=tilt_cue, allowed_no_face=allowed_no_face)


def _frame_results(ms: list[FrameMeasurement], g: _Gathered, ch: _Chosen, te: _Tilts,
                   cue: _Cues, allowed: np.ndarray, face_sign: np.ndarray, face_rule: str
                   ) -> list[FrameNormals]:
    """Step 5: one :class:`FrameNormals` per measurement (flags merged, lists for speed)."""
    n = len(ms)
    idx = ch.idx
    k_n = len(idx)
    code = np.zeros(n, dtype=np.int64)
    code[ch.rejected] |= 1
    code[ch.oversize] |= 64
    code[idx] |= (_HAS_BIT | 2 * cue.face_on + 4 * cue.edge_on + 8 * cue.tilt_cue
                  + 16 * (face_sign != 0))
    cand_all = np.full((n, 4, 3), math.nan)
    cand_all[idx] = te.cands
    allowed_all = np.zeros((n, 4), dtype=bool)
    allowed_all[idx] = allowed
    pos_of = np.full(n, -1)
    pos_of[idx] = np.arange(k_n)
    codes, pos_l = code.tolist(), pos_of.tolist()
    se_l, st_l, sa_l, b_l = te.se.tolist(), te.se_tilt.tolist(), te.se_az.tolist(), \
        te.beta.tolist()
    sc_l, z_l = cue.scale.tolist(), cue.z_off.tolist()
    fs_l, ds_l = face_sign.tolist(), cue.disk_seen.tolist()
    mk_l, rok_l, iok_l = g.marker[idx].tolist(), ch.r_ok.tolist(), ch.i_ok.tolist()
    rc_l = g.rim[idx, :2].tolist()
    ic_l = g.inner[idx, :2].tolist()
    src_l = ["inner" if x else "rim" for x in iok_l]
    ds_vals = (None, False, True)  # disk_seen codes −1, 0, 1
    flag_cache: dict[tuple[frozenset[str], int], frozenset[str]] = {}
    out: list[FrameNormals] = []
    nan = math.nan
    for i, m in enumerate(ms):
        key = (m.flags, codes[i])
        flags = flag_cache.get(key)
        if flags is None:
            fl = set(m.flags) - {"face_on", "edge_on"}
            if codes[i] & _HAS_BIT:
                fl.discard("face_cue")
            fl.update(name for name, bit in _BITS if codes[i] & bit)
            flags = flag_cache[key] = frozenset(fl)
        p = pos_l[i]
        if p < 0:
            out.append(FrameNormals(frame=int(m.frame), t=float(m.t), candidates=cand_all[i],
                                    allowed=allowed_all[i], se=nan, se_tilt=nan,
                                    se_azimuth=nan, tilt=nan, source="none", flags=flags,
                                    face_rule=face_rule))
            continue
        centre = face_centre = None
        if rok_l[p]:
            centre = face_centre = (rc_l[p][0], rc_l[p][1])
        if iok_l[p]:
            face_centre = (ic_l[p][0], ic_l[p][1])
        out.append(FrameNormals(
            frame=int(m.frame), t=float(m.t), candidates=cand_all[i], allowed=allowed_all[i],
            se=se_l[p], se_tilt=st_l[p], se_azimuth=sa_l[p], tilt=b_l[p], source=src_l[p],
            flags=flags, centre_uv=centre, face_centre_uv=face_centre, scale=sc_l[p],
            tilt_offset_z=z_l[p], disk_seen=ds_vals[ds_l[p] + 1], marker_seen=mk_l[p],
            face_sign=fs_l[p], face_rule=face_rule, allowed_no_face=cue.allowed_no_face[p]))
    return out


def frame_normals(m: FrameMeasurement, meta: TossMeta | None = None, *,
                  config: NormalsConfig | None = None,
                  face_rule: str | None = None) -> FrameNormals:
    """The four candidate normals of one frame, their cues and standard errors.

    :func:`normals_for_frames` of the one frame.

    Parameters
    ----------
    m : FrameMeasurement
        The frame's ellipses (docs/conventions.md §1 convention) and face evidence.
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
    rule = face_rule or (cfg.face_rule if cfg.face_rule != "auto" else "heads")
    rule = rule if cfg.face_cue else "none"
    _check_rule(rule)
    return normals_for_frames([m], meta, config=cfg, face_rule=rule)[0]


def apply_face_rule(fn: FrameNormals, rule: str) -> FrameNormals:
    """``fn`` with its face cue set by ``rule`` ("heads", "marker" or "none").

    ``allowed`` becomes ``allowed_no_face`` restricted to the face's sign of N_Z (if that
    leaves none, the face cue is dropped for the frame); the ``face_cue`` flag is set where
    a cue applies.
    """
    _check_rule(rule)
    if not fn.has_candidates:
        return replace(fn, face_rule=rule)
    base = fn.allowed_no_face if fn.allowed_no_face is not None else np.ones(4, bool)
    ds = np.array([{True: 1, False: 0, None: -1}[fn.disk_seen]])
    sign = _face_signs(rule, np.array([bool(fn.marker_seen)]), ds)
    allowed, sign = _apply_face_array(sign, np.asarray(fn.candidates)[None, :, 2],
                                      np.asarray(base, dtype=bool)[None, :])
    flags = set(fn.flags) - {"face_cue"}
    if sign[0]:
        flags.add("face_cue")
    return replace(fn, allowed=allowed[0], face_sign=int(sign[0]), face_rule=rule,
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
    return _rule_from_counts(n_yes, n_no, n_marker, cfg)


def normals_for_toss(measurements: Sequence[FrameMeasurement], meta: TossMeta | None = None, *,
                     config: NormalsConfig | None = None) -> list[FrameNormals]:
    """:func:`frame_normals` of every measurement, in time order (computed together by
    :func:`normals_for_frames`).

    The face rule is ``config.face_rule``, or, if ``auto``, the one :func:`decide_face_rule`
    finds for these frames (recorded in each frame's ``face_rule``).
    """
    out = normals_for_frames(measurements, meta, config=config)
    out.sort(key=lambda f: (f.t, f.frame))
    n_c = sum(f.has_candidates for f in out)
    log.debug("normals: %d of %d frames have candidates", n_c, len(out))
    return out

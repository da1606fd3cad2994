"""The focal length of a pinhole camera from concentric circle pairs over a toss.

See :func:`estimate_focal_length`.

Conventions: those of :mod:`coinvision.camera.conics` (image, camera frame, conics,
ellipses; docs/conventions.md §1). Units: px, mm, rad.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from coinvision.camera.batched import (
    _as_ellipse_and_cov,
    _batch_centre_on,
    _batch_measure,
    _batch_pencil_ratio,
    _batch_predicted_poles_centred,
    _central_jacobian,
    _perturbations,
)
from coinvision.camera.conics import ConicLike
from coinvision.camera.poses import pencil_of_pair
from coinvision.camera.settings import DEFAULT_FOCAL_CONFIG, FocalLengthConfig
from coinvision.geometry.ellipse import Ellipse

log = logging.getLogger(__name__)

__all__ = ["FocalLengthConfig", "FocalLengthEstimate", "estimate_focal_length"]


# ============================================================================= focal length

@dataclass(frozen=True)
class FocalLengthEstimate:
    """Focal length from imaged concentric pairs (:func:`estimate_focal_length`).

    Unpacks as ``f, se_f, residuals = estimate``.

    Parameters
    ----------
    f_px : float
        Estimated focal length, px; ``inf`` when ``orthographic``.
    se_f_px : float
        Its standard error, px (``inf`` when orthographic): the frames' own scatter, which
        does not see a bias the frames share.
    f_lower_bound_px : float
        f is above this at the ``orthographic_z`` level (one-sided).
    orthographic : bool
        1/f is not significantly above 0: the data cannot tell the pinhole from the
        orthographic model (the two agree within the measurement error).
    inverse_f, se_inverse_f : float
        ĝ = 1/f̂, 1/px, and its standard error (the quantity actually estimated; ĝ may be
        ≤ 0 when orthographic).
    frame_f_px : numpy.ndarray
        (n,) per-frame estimates 1/g_k, px, one Gauss–Newton step from ĝ on that frame alone
        (``inf`` where g_k ≤ 0 or the frame is unusable).
    residuals : numpy.ndarray
        (n,) per-frame standardised residuals √χ²_k (2 d.o.f.) at f̂ (``inf`` where unusable).
    residuals_px : numpy.ndarray
        (n, 2) measured minus predicted image of the centre at f̂, px (0 where unusable).
    used : numpy.ndarray
        (n,) bool: the frame entered the final estimate.
    reasons : tuple of str
        Per frame: "" if used, else why not (e.g. "outlier", "ratio 0.61 ≠ 0.5").
    se_model_f_px : float
        The model error of f, px: how far f moves where every used frame's measured image of
        the centre is off by ``FocalLengthConfig.centre_bias_px`` in the direction that moves
        f most (a bias shared by the frames, which ``se_f_px`` does not see; ``inf`` when
        orthographic, NaN where not computed). docs/camera.md, "The estimated focal length".
    """

    f_px: float
    se_f_px: float
    f_lower_bound_px: float
    orthographic: bool
    inverse_f: float
    se_inverse_f: float
    frame_f_px: np.ndarray = field(repr=False)
    residuals: np.ndarray = field(repr=False)
    residuals_px: np.ndarray = field(repr=False)
    used: np.ndarray = field(repr=False)
    reasons: tuple[str, ...] = field(repr=False)
    se_model_f_px: float = float("nan")

    def __iter__(self) -> Iterator[object]:
        return iter((self.f_px, self.se_f_px, self.residuals))

    @property
    def n_used(self) -> int:
        """Number of frames in the final estimate."""
        return int(np.count_nonzero(self.used))




def _gauss_newton_1d(residuals: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                     whiten: np.ndarray, ok: np.ndarray, sel: np.ndarray, g0: float,
                     lo: float, hi: float, *, xtol: float, max_iter: int = 30) -> float | None:
    """The minimiser of Σ_sel ‖W_k·r_k(g)‖² over g ∈ [lo, hi] by Gauss–Newton from g0.

    ``residuals(gs)`` returns r (G, m, 2) and validity (G, m) at the trial values gs (G,)
    (one batched call per step: g and g ± δ, δ = 1e-4·g, for the central-difference
    Jacobian); ``whiten`` (m, 2, 2). Each step is clipped to [lo, hi] and halved while the
    cost does not decrease. Converged when the step is below ``xtol``: the stationary point
    of the cost, as a bounded scalar minimiser finds it, with a few batched evaluations
    instead of tens of single ones; also converged when the predicted decrease jr²/jj is
    below 1e-12 of the cost (rounding level). None if a selected frame turns invalid or the
    iteration does not converge (the caller then falls back to a bounded scalar
    minimisation).
    """
    def evaluate(g: float) -> tuple[float, float, float] | None:
        dg = 1e-4 * g
        r, valid = residuals(np.array([g, g + dg, g - dg]))
        if not np.all((valid & ok[None, :])[:, sel]):
            return None
        wr = (whiten[sel] @ r[:, sel][..., None])[..., 0]
        wj = (wr[1] - wr[2]) / (2.0 * dg)
        return float(np.sum(wr[0] * wr[0])), float(np.sum(wj * wr[0])), float(np.sum(wj * wj))

    g = min(max(g0, lo), hi)
    cur = evaluate(g)
    if cur is None:
        return None
    for _ in range(max_iter):
        cost, jr, jj = cur
        if not jj > 0:
            return None
        step = -jr / jj
        if jr * jr / jj <= 1e-12 * cost:     # the predicted decrease is at rounding level
            return min(max(g + step, lo), hi)
        for _half in range(30):
            g_new = min(max(g + step, lo), hi)
            if abs(g_new - g) <= xtol:
                return g_new
            new = evaluate(g_new)
            if new is None:
                return None
            if new[0] <= cost * (1.0 + 1e-13):
                break
            step *= 0.5
        else:
            return None
        g, cur = g_new, new
    return None


def estimate_focal_length(pairs: Sequence[tuple[ConicLike, ConicLike]], *,
                          principal_point: tuple[float, float], ratio: float,
                          config: FocalLengthConfig | None = None) -> FocalLengthEstimate:
    """Focal length, px, from many views of the same concentric pair by one camera.

    Parameters
    ----------
    pairs : sequence of (outer, inner)
        Per frame the images of the outer and the inner circle (Ellipse, EllipseFit — whose
        covariance then weights the frame —, 6 coefficients or 3×3 matrix), px.
    principal_point : (float, float), keyword-only
        (u0, v0), px (usually the image centre ((W − 1)/2, (H − 1)/2)).
    ratio : float, keyword-only
        Inner/outer radius ratio ρ ∈ (0, 1).
    config : FocalLengthConfig, optional, keyword-only

    Returns
    -------
    FocalLengthEstimate
        Unpacks as ``f, se_f, residuals``.

    Notes
    -----
    Per frame the pair gives, camera-free, the image of the common centre (the pole of the
    vanishing line, :func:`pencil_of_pair`). For a trial f, the outer conic alone has two
    poses (:func:`circle_poses`), each predicting where the centre is imaged (the pole of its
    vanishing line w.r.t. the conic); the perspective offset of that point from the ellipse
    centre scales like 1/f. The residual r_k(g) — measured minus the nearer prediction, px,
    g = 1/f — is whitened by its delta-method covariance (from the ellipses' covariances,
    evaluated at a first estimate) and Σ‖r_k‖² minimised over g: a log-spaced grid over
    ``f_range`` (its residuals computed once, in one batched call), then Gauss–Newton in g
    inside the grid minimum's bracket (3 trial values per batched call; a bounded scalar
    minimisation only if it fails); frames whose √χ²_k exceeds ``outlier_z`` times a robust
    scale are dropped and the fit repeated (fits memoised per selection of frames).
    se(ĝ) = s/√(Σ‖∂r_k/∂g‖²) with s² the residual variance per degree of freedom (the
    frame-to-frame spread; floored at 1, i.e. never below the delta-method value). The
    vanishing line itself, and with it the classic circular-points equation for f (Kim, Kim
    & Kweon 2005), is too poorly measured with fitted ellipses: in the benchmark it had 4 %
    median and 20 % worst error, against about 1 % here.

    Raises
    ------
    ValueError
        If fewer than ``min_frames`` frames are usable, or `ratio` is outside (0, 1).
    """
    cfg = config or DEFAULT_FOCAL_CONFIG
    if not 0 < ratio < 1:
        raise ValueError(f"ratio must lie in (0, 1), got {ratio!r}")
    u0, v0 = float(principal_point[0]), float(principal_point[1])
    p, cov, idx, reasons = _usable_pairs(pairs, ratio, cfg)
    pr = _measure_pairs(p, cov, u0, v0, ratio, cfg)
    m = len(idx)
    scale = max(float(np.max(np.hypot(pr.centre0[:, 0] - u0, pr.centre0[:, 1] - v0))), 1.0)
    g_lo, g_hi = 1.0 / (cfg.f_range[1] * scale), 1.0 / (cfg.f_range[0] * scale)
    fit = _InverseFocalFit(pr, np.geomspace(g_lo, g_hi, cfg.grid_points),
                           np.tile(np.eye(2) / max(cfg.centre_sigma_px, 1e-12), (m, 1, 1)))
    detectable = np.count_nonzero(pr.confident) >= cfg.min_frames
    used, g_hat, z_pred = _fit_tilted_frames(fit, pr, detectable, cfg)
    base = _rewhiten(fit, pr, g_hat, used)
    used, g_hat = _drop_outliers(fit, base, g_hat, cfg)
    lin = _linearise(pr, fit.whiten, g_hat, used)
    g_test = g_hat - lin.jr / lin.jj if (lin.jj > 0 and g_hat <= g_lo * (1 + 1e-6)) else g_hat
    z_orth = cfg.orthographic_z
    se_g = lin.se_g
    bound = 1.0 / (max(g_test, 0.0) + z_orth * se_g) if se_g > 0 else math.inf
    orthographic = not (detectable and g_test > z_orth * se_g)
    if orthographic:
        f, se_f, se_model = math.inf, math.inf, math.inf
        log.info("focal length: orthographic-compatible (%d frames with a resolved tilt; "
                 "1/f = %.3g ± %.3g, f > %.0f px)", int(np.count_nonzero(pr.confident)),
                 g_test, se_g, bound)
    else:
        f, se_f = 1.0 / g_test, se_g / g_test ** 2
        se_model = lin.shared_bias_g(used, cfg.centre_bias_px) / g_test ** 2
    frame_f, chi, res_px, used_all = _per_frame_outputs(
        len(pairs), idx, reasons, pr, lin, g_hat, used, base, z_pred, detectable)
    return FocalLengthEstimate(
        f_px=f, se_f_px=se_f, f_lower_bound_px=bound, orthographic=orthographic,
        inverse_f=g_test, se_inverse_f=se_g, frame_f_px=frame_f, residuals=chi,
        residuals_px=res_px, used=used_all, reasons=tuple(reasons), se_model_f_px=se_model)


def _usable_pairs(pairs: Sequence[tuple[ConicLike, ConicLike]], ratio: float,
                  cfg: FocalLengthConfig) -> tuple[np.ndarray, np.ndarray, list[int], list[str]]:
    """The frames whose pair reads as ellipses with the known radius ratio.

    Parameters
    ----------
    pairs : sequence of (outer, inner)
        As for :func:`estimate_focal_length`, px.
    ratio : float
        The known inner/outer radius ratio ρ.
    cfg : FocalLengthConfig

    Returns
    -------
    p : numpy.ndarray
        (m, 10) the usable frames' outer then inner ellipse parameters (cx, cy, a, b, θ), px
        and rad.
    cov : numpy.ndarray
        (m, 10, 10) their block-diagonal covariance.
    idx : list of int
        The usable frames' positions in ``pairs``.
    reasons : list of str
        Per frame of ``pairs``: "" or why it is not usable (updated later by the caller).

    Raises
    ------
    ValueError
        If fewer than ``cfg.min_frames`` frames are usable.
    """
    reasons = [""] * len(pairs)
    rows, covs, idx = [], [], []
    cand: list[tuple[int, Ellipse, Ellipse, np.ndarray]] = []
    for k, (outer, inner) in enumerate(pairs):
        try:
            eo, co = _as_ellipse_and_cov(outer, cfg)
            ei, ci = _as_ellipse_and_cov(inner, cfg)
        except (ValueError, np.linalg.LinAlgError) as exc:
            reasons[k] = str(exc)
            continue
        cov = np.zeros((10, 10))
        cov[:5, :5], cov[5:, 5:] = co, ci
        cand.append((k, eo, ei, cov))
    # the pencils' consistency, all pairs at once (pencil_of_pair only to name a failure)
    p_all = np.array([np.concatenate((eo.params, ei.params)) for _, eo, ei, _ in cand])
    measured, valid_p = (_batch_pencil_ratio(p_all, ratio) if cand
                         else (np.zeros(0), np.zeros(0, bool)))
    for j, (k, eo, ei, cov) in enumerate(cand):
        rho = float(measured[j])
        if not (valid_p[j] and eo.b > 0 and ei.b > 0):
            try:
                rho = pencil_of_pair(eo, ei, ratio=ratio).measured_ratio
            except (ValueError, np.linalg.LinAlgError) as exc:
                reasons[k] = str(exc)
                continue
        if abs(rho - ratio) > cfg.ratio_tolerance:
            reasons[k] = f"ratio {rho:.3g} ≠ {ratio:.3g}"
            continue
        rows.append(p_all[j])
        covs.append(cov)
        idx.append(k)
    if len(idx) < cfg.min_frames:
        raise ValueError(f"only {len(idx)} usable frames for the focal length "
                         f"(need {cfg.min_frames})")
    return np.array(rows), np.array(covs), idx, reasons


@dataclass(frozen=True)
class _MeasuredPairs:
    """What the usable pairs measure, camera-free, and their perturbed copies (step 2).

    Attributes (m usable frames; ``_q`` arrays: 20 perturbed copies per frame, frame-major)
    ----------
    p, cov : numpy.ndarray
        (m, 10), (m, 10, 10): the pairs' parameters and covariance (:func:`_usable_pairs`).
    u0, v0 : float
        Principal point, px.
    minor : numpy.ndarray
        (m, 2) the outer ellipse's minor-axis direction m̂ in (u, v).
    pole0, centre0, ct0 : numpy.ndarray
        The measured image of the common centre (m, 2), px; the outer ellipse's centre (m, 2),
        px; the outer conics centred on the principal point (m, 3, 3).
    q, h, pole_q, ct_q : numpy.ndarray
        The perturbed parameters (20m, 10) and steps (:func:`_perturbations`), their centre
        images and centred conics.
    ok : numpy.ndarray
        (m,) bool: the pencil is valid, also under every perturbation.
    se_off, z_tilt, sign : numpy.ndarray
        (m,) the standard error of the centre image's offset along m̂, px; |offset| / se; the
        offset's sign (±1).
    confident : numpy.ndarray
        (m,) bool: ``ok`` and the tilt resolved (z_tilt ≥ ``tilt_z``).
    """

    p: np.ndarray
    cov: np.ndarray
    u0: float
    v0: float
    minor: np.ndarray
    pole0: np.ndarray
    centre0: np.ndarray
    ct0: np.ndarray
    q: np.ndarray
    h: np.ndarray
    pole_q: np.ndarray
    ct_q: np.ndarray
    ok: np.ndarray
    se_off: np.ndarray
    z_tilt: np.ndarray
    sign: np.ndarray
    confident: np.ndarray
    #: :meth:`residuals0` per trial value g (1/px): (residuals (m, 2), validity (m,)).
    _memo0: dict[float, tuple[np.ndarray, np.ndarray]] = field(
        default_factory=dict, init=False, repr=False, compare=False)

    def residuals(self, gs: np.ndarray, pole: np.ndarray, c_t: np.ndarray, centre: np.ndarray,
                  rep: int) -> tuple[np.ndarray, np.ndarray]:
        """Measured minus predicted centre image (G, k, 2), px, for the trial values gs (G,).

        The prediction is the pose whose offset from the ellipse centre along m̂ has the
        measured offset's sign; validity (G, k). One batched evaluation for all of gs (1/px).
        ``c_t``: the outer conics centred on the principal point (:func:`_batch_centre_on`);
        ``rep``: the copies per frame (1, or 20 for the perturbed ones).
        """
        gs = np.atleast_1d(np.asarray(gs, dtype=float))
        n_g, k = len(gs), len(c_t)
        pred, valid = _batch_predicted_poles_centred(np.tile(c_t, (n_g, 1, 1)),
                                                     np.repeat(gs, k), self.u0, self.v0)
        pred, valid = pred.reshape(n_g, k, 2, 2), valid.reshape(n_g, k)
        d = pole[None, :, None, :] - pred
        off = np.sum((pred - centre[None, :, None, :])
                     * np.repeat(self.minor, rep, axis=0)[None, :, None, :], axis=3)
        pick = np.argmax(off * np.repeat(self.sign, rep)[None, :, None], axis=2)
        return np.take_along_axis(d, pick[..., None, None], axis=2)[:, :, 0], valid

    def residuals0(self, gs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`residuals` of the measured (unperturbed) pairs, (G, m, 2) px and (G, m).

        Memoised per trial value: the fit asks for the same g (and g ± δ) several times
        (each Gauss–Newton run starts at a grid point, the outlier pass and the
        linearisation return to ĝ). The values not seen yet are computed in one batched
        call; each trial value's rows do not depend on the others in the batch, so this
        gives the same numbers, to the bit, as computing them all again."""
        gs = np.atleast_1d(np.asarray(gs, dtype=float))
        if not np.all(np.isfinite(gs)):      # (NaN is no dictionary key)
            return self.residuals(gs, self.pole0, self.ct0, self.centre0, 1)
        memo = self._memo0
        todo = [g for g in dict.fromkeys(gs.tolist()) if g not in memo]
        if todo:
            r, valid = self.residuals(np.array(todo), self.pole0, self.ct0, self.centre0, 1)
            for j, g in enumerate(todo):
                memo[g] = (r[j], valid[j])
        got = [memo[g] for g in gs.tolist()]
        return np.stack([x[0] for x in got]), np.stack([x[1] for x in got])


def _measure_pairs(p: np.ndarray, cov: np.ndarray, u0: float, v0: float, ratio: float,
                   cfg: FocalLengthConfig) -> _MeasuredPairs:
    """The centre's image per usable pair, its perturbed copies and the camera-free tilt test.

    Parameters
    ----------
    p, cov : numpy.ndarray
        From :func:`_usable_pairs` (px, rad).
    u0, v0 : float
        Principal point, px.
    ratio : float
        Inner/outer radius ratio ρ.
    cfg : FocalLengthConfig
        ``tilt_z``: the offset's z above which a frame's tilt counts as resolved.
    """
    m = len(p)
    minor = np.column_stack((np.sin(p[:, 4]), -np.cos(p[:, 4])))   # m̂ in (u, v)
    pole0, cpx0, valid0 = _batch_measure(p, p[:, :3], 1, ratio)
    centre0 = p[:, :2]
    q, h = _perturbations(p, cov)
    pole_q, cpx_q, valid_q = _batch_measure(q, p[:, :3], 20, ratio)
    ct0, ct_q = _batch_centre_on(cpx0, u0, v0), _batch_centre_on(cpx_q, u0, v0)
    ok = valid0 & np.all(valid_q.reshape(m, 20), axis=1)
    # camera-free tilt: the offset of the centre's image along m̂ and its standard error
    offset0 = np.einsum("mi,mi->m", pole0 - centre0, minor)
    off_q = np.einsum("mi,mi->m", pole_q - q[:, :2], np.repeat(minor, 20, axis=0))
    jac_off = _central_jacobian(off_q[:, None], h)[..., 0]                 # (m, 10)
    se_off = np.sqrt(np.maximum(np.einsum("mp,mpq,mq->m", jac_off, cov, jac_off), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        z_tilt = np.where(se_off > 0, np.abs(offset0) / se_off, 0.0)
    sign = np.where(offset0 >= 0, 1.0, -1.0)
    confident = ok & (z_tilt >= cfg.tilt_z)
    return _MeasuredPairs(p, cov, u0, v0, minor, pole0, centre0, ct0, q, h, pole_q, ct_q, ok,
                          se_off, z_tilt, sign, confident)


class _InverseFocalFit:
    """The whitened least-squares fit of g = 1/f (1/px) to a selection of frames (step 3).

    A log-spaced grid of g (its residuals computed once, in one batched call), then
    Gauss–Newton inside the grid minimum's bracket (a bounded scalar minimisation only if it
    fails); the minimisers are memoised per selection of frames, for the current whitening
    ``whiten`` (m, 2, 2).
    """

    def __init__(self, pairs: _MeasuredPairs, grid: np.ndarray, whiten: np.ndarray) -> None:
        self.pairs = pairs
        self.grid = grid
        self.whiten = whiten
        # the residuals on the grid do not depend on the whitening or the frames selected
        self._r_grid, self._valid_grid = pairs.residuals0(grid)
        self._chi2_grid: np.ndarray | None = None
        self._fits: dict[bytes, float] = {}

    def rewhiten(self, whiten: np.ndarray) -> None:
        """Use the whitening ``whiten`` (m, 2, 2) from now on (the memoised fits are dropped)."""
        self.whiten = whiten
        self._chi2_grid = None
        self._fits.clear()

    def chi2_of(self, r: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Whitened χ² (G, m) of residuals (G, m, 2) px; 1e12 where not valid or not ok."""
        wr = (self.whiten @ r[..., None])[..., 0]
        return np.where(valid & self.pairs.ok, np.sum(wr * wr, axis=2), 1e12)

    def chi2(self, g: float) -> np.ndarray:
        """Per-frame whitened χ² (m,) at g, 1/px."""
        return self.chi2_of(*self.pairs.residuals0(np.array([g])))[0]

    def __call__(self, sel: np.ndarray, start: float | None = None) -> float:
        """The minimiser ĝ, 1/px, of Σ_sel χ²_k(g); Gauss–Newton from ``start`` if bracketed."""
        key = sel.tobytes()
        if key in self._fits:
            return self._fits[key]
        if self._chi2_grid is None:
            self._chi2_grid = self.chi2_of(self._r_grid, self._valid_grid)
        grid = self.grid
        cost = np.sum(self._chi2_grid[:, sel], axis=1)
        i = int(np.argmin(cost))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        # the grid's bracket as before; Gauss–Newton from the last minimiser if inside it
        g0 = start if start is not None and lo <= start <= hi else float(grid[i])
        g = _gauss_newton_1d(self.pairs.residuals0, self.whiten, self.pairs.ok, sel, g0, lo, hi,
                             xtol=1e-9 * hi)
        if g is None:  # rare: scipy only here, not at import or on every call
            from scipy.optimize import minimize_scalar

            res = minimize_scalar(lambda g: float(np.sum(self.chi2(g)[sel])), bounds=(lo, hi),
                                  method="bounded", options={"xatol": 1e-9 * hi})
            g = float(res.x)
        self._fits[key] = g
        return g


def _fit_tilted_frames(fit: _InverseFocalFit, pr: _MeasuredPairs, detectable: bool,
                       cfg: FocalLengthConfig) -> tuple[np.ndarray, float, np.ndarray]:
    """The first ĝ (1/px) on the frames whose tilt is resolved, re-selected on the prediction.

    Returns the frames used (m,) bool, ĝ and the predicted tilt z (m,) of each frame (the
    measured z_tilt when the tilt is detectable in too few frames: then all ``ok`` frames).

    Raises
    ------
    ValueError
        If fewer than ``cfg.min_frames`` frames are usable.
    """
    used = pr.confident.copy() if detectable else pr.ok.copy()
    if np.count_nonzero(used) < cfg.min_frames:
        raise ValueError(f"only {np.count_nonzero(used)} usable frames for the focal length "
                         f"(need {cfg.min_frames})")
    g_hat = fit(used)
    if not detectable:
        return used, g_hat, pr.z_tilt
    # select on the *predicted* tilt signal, which does not depend on the noise of the
    # measured offset (selecting on the measured |z| would bias f low on weak frames)
    for _ in range(2):
        pred, _ = _batch_predicted_poles_centred(pr.ct0, g_hat, pr.u0, pr.v0)
        half = 0.5 * np.abs(np.einsum("mi,mi->m", pred[:, 0] - pred[:, 1], pr.minor))
        with np.errstate(divide="ignore", invalid="ignore"):
            z_pred = np.where(pr.se_off > 0, half / pr.se_off, 0.0)
        used = pr.ok & (z_pred >= cfg.tilt_z)
        if np.count_nonzero(used) < cfg.min_frames:
            used = pr.confident.copy()
            break
        g_hat = fit(used, g_hat)
    return used, g_hat, z_pred


def _rewhiten(fit: _InverseFocalFit, pr: _MeasuredPairs, g_hat: float,
              used: np.ndarray) -> np.ndarray:
    """Whiten ``fit`` by the residuals' delta-method covariance at ĝ (1/px).

    Returns the frames still usable: ``used`` and valid under every perturbation, (m,) bool.
    """
    m = len(pr.p)
    r_q, valid_r = pr.residuals(np.array([g_hat]), pr.pole_q, pr.ct_q, pr.q[:, :2], 20)
    r_q, valid_r = r_q[0], valid_r[0]
    jac = _central_jacobian(r_q, pr.h)                                     # (m, 10, 2)
    sig_r = np.einsum("mpi,mpq,mqj->mij", jac, pr.cov, jac) + 1e-12 * np.eye(2)
    fit.rewhiten(np.linalg.inv(np.linalg.cholesky(sig_r)))
    return used & np.all(valid_r.reshape(m, 20), axis=1)


def _drop_outliers(fit: _InverseFocalFit, base: np.ndarray, g_hat: float,
                   cfg: FocalLengthConfig) -> tuple[np.ndarray, float]:
    """Refit ĝ (1/px) dropping frames with √χ²_k above ``outlier_z`` × a robust scale.

    Returns the frames used (m,) bool and ĝ.
    """
    used = base.copy()
    for _ in range(cfg.max_iter):
        g_hat = fit(used, g_hat)
        c2 = fit.chi2(g_hat)
        robust = float(np.median(c2[used])) / (2.0 * math.log(2.0))
        new_used = base & (c2 <= cfg.outlier_z ** 2 * max(robust, 1.0))
        if np.count_nonzero(new_used) < cfg.min_frames or np.array_equal(new_used, used):
            break
        used = new_used
    return used, g_hat


@dataclass(frozen=True)
class _Linearisation:
    """The fit linearised at ĝ (:func:`_linearise`).

    Attributes
    ----------
    r0 : numpy.ndarray
        (m, 2) residuals at ĝ, px.
    jj_k, jr_k, c2 : numpy.ndarray
        (m,) per frame: ‖W∂r/∂g‖², (W∂r/∂g)·(Wr), ‖Wr‖².
    jb_k : numpy.ndarray
        (m,) per frame ‖WᵀW∂r/∂g‖ (1/px per unit g): a displacement b of the frame's
        residual moves the whitened fit's ĝ by (W∂r/∂g)·(Wb)/jj, at most ‖b‖·jb_k/jj.
    jj, jr : float
        Their sums over the frames used.
    se_g : float
        Standard error of ĝ, 1/px.
    """

    r0: np.ndarray
    jj_k: np.ndarray
    jr_k: np.ndarray
    c2: np.ndarray
    jj: float
    jr: float
    se_g: float
    jb_k: np.ndarray

    def shared_bias_g(self, used: np.ndarray, bias_px: float) -> float:
        """The largest move of ĝ (1/px) that a displacement of ``bias_px`` px of every
        ``used`` frame's residual makes (each in the direction that moves ĝ most): the
        model error a bias shared by the frames brings, which ``se_g`` does not see (it
        does not average out over the frames)."""
        return float(bias_px * np.sum(self.jb_k[used]) / self.jj) if self.jj > 0 else math.inf


def _linearise(pr: _MeasuredPairs, whiten: np.ndarray, g_hat: float,
               used: np.ndarray) -> _Linearisation:
    """Linearisation at ĝ (1/px): its standard error, the unconstrained step's terms, per frame.

    se(ĝ) = s/√(Σ‖∂r_k/∂g‖²), s² the residual variance per degree of freedom floored at 1.
    """
    dg = 1e-4 * g_hat
    (r0, rp, rm), _ = pr.residuals0(np.array([g_hat, g_hat + dg, g_hat - dg]))
    wr = np.einsum("mij,mj->mi", whiten, r0)
    wj = np.einsum("mij,mj->mi", whiten, (rp - rm) / (2 * dg))
    jj_k, jr_k, c2 = (np.einsum("mi,mi->m", a, b) for a, b in ((wj, wj), (wj, wr), (wr, wr)))
    jj, jr = float(np.sum(jj_k[used])), float(np.sum(jr_k[used]))
    mu = int(np.count_nonzero(used))
    s2 = max(float(np.sum(c2[used])) / max(2 * mu - 1, 1), 1.0)
    se_g = math.sqrt(s2 / jj) if jj > 0 else math.inf
    jb_k = np.linalg.norm(np.einsum("mji,mj->mi", whiten, wj), axis=1)
    return _Linearisation(r0, jj_k, jr_k, c2, jj, jr, se_g, jb_k)


def _per_frame_outputs(n: int, idx: list[int], reasons: list[str], pr: _MeasuredPairs,
                       lin: _Linearisation, g_hat: float, used: np.ndarray, base: np.ndarray,
                       z_pred: np.ndarray, detectable: bool,
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per frame of the caller's ``n``, in its order: f_k (px), √χ²_k, residual (px), used.

    ``reasons`` is completed in place (why a usable frame was not used).
    """
    frame_f = np.full(n, np.inf)
    chi = np.full(n, np.inf)
    res_px = np.zeros((n, 2))
    used_all = np.zeros(n, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        g_k = np.where(lin.jj_k > 0, g_hat - lin.jr_k / lin.jj_k, -1.0)
    for j, k in enumerate(idx):
        used_all[k] = bool(used[j])
        if not pr.ok[j]:
            reasons[k] = "degenerate pencil under perturbation"
            continue
        chi[k], res_px[k] = math.sqrt(lin.c2[j]), lin.r0[j]
        frame_f[k] = 1.0 / g_k[j] if g_k[j] > 0 else math.inf
        if detectable and not base[j] and not used[j]:
            reasons[k] = f"tilt not resolved in this frame (predicted |z| = {z_pred[j]:.2g})"
        elif not used[j]:
            reasons[k] = "outlier"
    return frame_f, chi, res_px, used_all

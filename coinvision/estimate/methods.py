"""The ψ estimates and their 95% intervals, the up direction K, τ(t) and p's interval.

Conventions: camera frame (docs/conventions.md §1), angles rad, ω rad/s, times s. ψ ∈ [0, π]
is the angle between the heads normal and M̂, M̂ oriented so the normal turns counter-clockwise
about it (docs/conventions.md §3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coinvision.blas import one_thread
from coinvision.geometry.plane import _DEGENERATE_EIG, fit_plane
from coinvision.normals.model import PrecessionFit, axis_basis, fit_precession, initial_guess
from coinvision.physics.probability import p_same_side

__all__ = [
    "BerryEstimate",
    "PlaneEstimate",
    "UpDirection",
    "berry_estimate",
    "bootstrap_plane_psi",
    "fit_tau",
    "marker_angles",
    "model_estimate",
    "p_interval",
    "plane_estimate",
    "pose_misfit",
    "pose_misfit_se",
    "spread_dof",
    "t975",
    "up_from_track",
    "welch_dof",
]

Z95 = 1.959963984540054


@dataclass(frozen=True)
class PlaneEstimate:
    """ψ from the plane fit (the paper's §5.2) with a bootstrap-over-frames 95% interval.

    ``psi`` rad; ``ci95`` (lo, hi) rad; ``axis`` (3,) M̂; ``d`` = cos ψ; ``rms`` residual;
    ``boot`` the bootstrap ψ values.
    """

    psi: float
    ci95: tuple[float, float]
    axis: np.ndarray
    d: float
    rms: float
    n: int
    boot: np.ndarray = field(repr=False)


def plane_estimate(normals: np.ndarray, t: np.ndarray, *, weights: np.ndarray | None = None,
                   n_boot: int = 1000, seed: int = 0) -> PlaneEstimate:
    """Plane fit ψ = arccos d (docs/conventions.md §3) and its percentile bootstrap interval.

    Frames are resampled with replacement (seeded); each resample's M̂ is signed to agree with
    the full fit's (so ψ and π − ψ are not mixed). The resamples are fitted all at once
    (:func:`bootstrap_plane_psi`); a resample that :func:`~coinvision.geometry.plane.fit_plane`
    would reject (fewer than 3 weighted normals, no plane) is left out.
    """
    nv, t = np.asarray(normals, float), np.asarray(t, float)
    pf = fit_plane(nv, times=t, weights=weights)
    rng = np.random.default_rng(seed)
    n = len(t)
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    boot_a = np.zeros(0)
    if n_boot > 0:
        boot_a = bootstrap_plane_psi(nv, w, pf.axis, rng.integers(0, n, (n_boot, n)))
    if len(boot_a) >= 10:
        lo, hi = np.percentile(boot_a, [2.5, 97.5])
    else:
        lo = hi = float("nan")
    return PlaneEstimate(psi=float(pf.psi), ci95=(float(lo), float(hi)), axis=pf.axis,
                         d=float(pf.d), rms=float(pf.rms), n=pf.n, boot=boot_a)


def bootstrap_plane_psi(normals: np.ndarray, weights: np.ndarray, axis: np.ndarray,
                        idx: np.ndarray) -> np.ndarray:
    """ψ of the plane fit (docs/conventions.md §3) of each resample ``normals[idx[b]]``, batched.

    Parameters
    ----------
    normals : (n, 3) unit normals; weights : (n,) ≥ 0; axis : (3,) the full fit's M̂.
    idx : (B, n) int, the resamples' frame indices.

    Returns
    -------
    numpy.ndarray
        ψ (rad) of the resamples that :func:`~coinvision.geometry.plane.fit_plane` accepts, in
        resample order: m the smallest eigenvector of the weighted covariance, signed so that
        m·``axis`` ≥ 0 after fit_plane's d ≥ 0 rule (as fitting each resample without times
        and then agreeing with ``axis``), ψ = arccos(m·mean).
    """
    nv = np.asarray(normals, float)
    w = np.asarray(weights, float)
    b, n = idx.shape
    # resample b takes frame k counts[b, k] times: weighted moments by matrix products
    counts = np.bincount((idx + n * np.arange(b)[:, None]).ravel(),
                         minlength=b * n).reshape(b, n)
    wb = counts * w[None, :]
    wsum = wb.sum(axis=1)
    ok = (np.count_nonzero(wb > 0, axis=1) >= 3) & (wsum > 0)
    wsum = np.where(ok, wsum, 1.0)
    mu = (w @ nv) / max(float(w.sum()), 1e-300)  # centring for the moments' precision
    nc = nv - mu
    with one_thread():  # the same bits in a single toss and in a batch's workers
        s1 = (wb @ nc) / wsum[:, None]
        s2 = (wb @ (nc[:, :, None] * nc[:, None, :]).reshape(n, 9)).reshape(b, 3, 3)
    cov = s2 / wsum[:, None, None] - s1[:, :, None] * s1[:, None, :]
    mean = s1 + mu
    m, lam2 = _smallest_eigvecs(cov, np.asarray(axis, float))
    ok &= lam2 >= _DEGENERATE_EIG
    d = np.einsum("bi,bi->b", m, mean)
    m = np.where((d < 0)[:, None], -m, m)  # fit_plane without times: d ≥ 0
    d = np.abs(d)
    d = np.where(m @ np.asarray(axis, float) >= 0, d, -d)
    return np.arccos(np.clip(d[ok], -1.0, 1.0))


def _smallest_eigvecs(cov: np.ndarray, start: np.ndarray, *, max_iter: int = 8
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Unit eigenvectors of the smallest eigenvalue of symmetric 3×3 matrices (B, 3, 3), and
    their middle eigenvalues (B,).

    Inverse iteration from ``start`` with the adjugate (adj C = det C · C⁻¹, no division):
    the error shrinks by λ₁/λ₂ per step, ~10⁻⁵ for normals on a circle. A matrix whose vector
    has not converged (‖Cv − λv‖ > 10⁻¹² λ₂, e.g. nearly degenerate) is left to
    numpy.linalg.eigh. λ₂ from the invariants: λ₂ + λ₃ = tr C − λ₁, λ₂λ₃ = tr adj C − λ₁(λ₂ +
    λ₃).
    """
    c = cov
    c00, c01, c02 = c[:, 0, 0], c[:, 0, 1], c[:, 0, 2]
    c11, c12, c22 = c[:, 1, 1], c[:, 1, 2], c[:, 2, 2]
    a00, a01, a02 = c11 * c22 - c12 * c12, c02 * c12 - c01 * c22, c01 * c12 - c02 * c11
    a11, a12, a22 = c00 * c22 - c02 * c02, c01 * c02 - c00 * c12, c00 * c11 - c01 * c01
    n = len(c)
    x, y, z = (np.full(n, float(v)) for v in start)
    with np.errstate(invalid="ignore", divide="ignore"):
        for it in range(max_iter):
            x, y, z = (a00 * x + a01 * y + a02 * z, a01 * x + a11 * y + a12 * z,
                       a02 * x + a12 * y + a22 * z)
            nrm = np.sqrt(x * x + y * y + z * z)
            x, y, z = x / nrm, y / nrm, z / nrm
            if it < 2:
                continue
            cx = c00 * x + c01 * y + c02 * z
            cy = c01 * x + c11 * y + c12 * z
            cz = c02 * x + c12 * y + c22 * z
            lam1 = x * cx + y * cy + z * cz
            s = (c00 + c11 + c22) - lam1
            p = (a00 + a11 + a22) - lam1 * s
            lam2 = 0.5 * (s - np.sqrt(np.maximum(s * s - 4 * p, 0.0)))
            res = np.sqrt((cx - lam1 * x) ** 2 + (cy - lam1 * y) ** 2 + (cz - lam1 * z) ** 2)
            good = np.isfinite(res) & (res <= 1e-12 * np.abs(lam2))
            if good.all():
                break
    v = np.column_stack([x, y, z])
    bad = ~good
    if bad.any():
        evals, evecs = np.linalg.eigh(c[bad])
        v[bad] = evecs[:, :, 0]
        lam2 = lam2.copy()
        lam2[bad] = evals[:, 1]
    return v, lam2


def pose_misfit(normals: np.ndarray, t: np.ndarray, axis: np.ndarray, psi: float
                ) -> tuple[float, float]:
    """The model-misfit standard error of ψ (rad) estimated from the toss itself, and its
    degrees of freedom.

    Each frame's own angle to the axis, ψ_k = ∠(N_k, M̂), scatters about ψ by its
    measurement error, and part of that error is a bias the frames share: the edge and
    ellipse fits' bias under noise and blur, and errors that depend on the coin's pose in the
    image (the blur's pull on curved edges, the edge model's misfit at a given tilt), which
    repeat every revolution of N about M̂. A mean over frames does not average such errors
    away, nor does a mean over revolutions, and the fit absorbs their common part into ψ,
    where no residual shows it. The term bounds that part by the size of the per-frame
    scatter: the robust spread of ψ_k − ψ (1.4826 × median absolute deviation), not divided
    by the number of frames or of revolutions. Frames nearer the mirror cone (ψ_k closer to
    π − ψ than to ψ: a normal with the wrong sign pattern, which the robust model fit sets
    aside) are left out of the spread. No constant is tuned: the term is what this toss's
    normals say.

    The degrees of freedom are those of the spread itself (:func:`spread_dof`): how many
    independent pieces of the deviations it rests on, counted by splitting them into their
    pose harmonics (a misfit that follows the pose concentrates in a few) and the rest
    (docs/conventions.md §4, "Intervals").

    Parameters
    ----------
    normals : (n, 3) resolved unit normals (camera frame); t : (n,) times, s.
    axis : (3,) unit M̂; psi : ψ, rad.

    Returns
    -------
    se : float
        The standard error, rad (0 for fewer than 3 frames).
    dof : float
        Its degrees of freedom (≥ 1).
    """
    nv, t = np.asarray(normals, float), np.asarray(t, float)
    if len(t) < 3:
        return 0.0, 1.0
    m = np.asarray(axis, float)
    ang = np.arccos(np.clip(nv @ m, -1.0, 1.0))
    near = np.abs(ang - psi) <= np.abs(ang - (math.pi - psi))  # not on the mirror cone
    sel = near if np.count_nonzero(near) >= 3 else np.ones(len(t), bool)
    dev = ang[sel] - psi
    spread = 1.4826 * float(np.median(np.abs(dev - np.median(dev))))
    g1, g2 = axis_basis(m)
    order = np.argsort(t)
    ph = np.unwrap(np.arctan2(nv[order] @ g2, nv[order] @ g1))
    dt = np.diff(t[order])
    good = dt > 0
    per_rev = math.inf
    if good.any():
        step = abs(float(np.median(np.diff(ph)[good] / dt[good]))) * float(np.median(dt[good]))
        per_rev = 2 * math.pi / step if step > 0 else math.inf
    theta = np.arctan2(nv[sel] @ g2, nv[sel] @ g1)
    return spread, spread_dof(dev, theta, frames_per_rev=per_rev)


def spread_dof(dev: np.ndarray, theta: np.ndarray, *, frames_per_rev: float) -> float:
    """Degrees of freedom of the spread of per-frame deviations that may follow the pose.

    The deviations ``dev`` (rad, the frames' ψ_k − ψ) at precession phases ``theta`` (rad,
    the normal's azimuth about M̂) are split, by an orthonormal basis of the observed frames,
    into the three directions the fit has used up (the constant, which is ψ, and the first
    harmonic cos θ, sin θ, which is the tilt of M̂), the pose harmonics j = 2 … H (a cos jθ,
    sin jθ pair each), and the remainder. H = ⌊frames per revolution / 2⌋ (the harmonics the
    frames resolve, the Nyquist limit; at most as many as leave the remainder one dimension).
    A misfit that follows the pose puts its variance into a few harmonics; noise that does
    not spreads evenly over every direction. Each part's sum of squares SS_b is treated as
    λ_b χ²_{d_b} (d_b = 2 for a harmonic, n − 1 − 2H for the remainder), so the total SS =
    Σ SS_b, whose mean square is the spread², has Satterthwaite's degrees of freedom
    ν = (Σ SS_b)² / Σ (SS_b² / d_b): n − 3 or near it for white noise, 2 when one harmonic
    holds all the variance.

    Parameters
    ----------
    dev, theta : (n,) rad.
    frames_per_rev : float
        Frames per revolution of N about M̂ (inf: unknown, H as large as the frames allow).

    Returns
    -------
    float
        ν ≥ 1.
    """
    dev, theta = np.asarray(dev, float), np.asarray(theta, float)
    n = len(dev)
    h_max = (n - 4) // 2 + 1  # leaves the remainder n − 1 − 2H ≥ 1 dimension
    h = max(1, min(int(frames_per_rev // 2) if math.isfinite(frames_per_rev) else h_max,
                   h_max))
    cols = [np.ones(n), np.cos(theta), np.sin(theta)]
    for j in range(2, h + 1):
        cols += [np.cos(j * theta), np.sin(j * theta)]
    q, _ = np.linalg.qr(np.column_stack(cols))
    p = q.T @ dev
    ss = float(dev @ dev) - float(p[:3] @ p[:3])
    blocks = p[3:3 + 2 * (h - 1)].reshape(-1, 2)
    ss_h = np.sum(blocks * blocks, axis=1)
    ss_r = max(ss - float(ss_h.sum()), 0.0)
    d_r = n - 1 - 2 * h
    den = float(np.sum(ss_h * ss_h)) / 2.0 + (ss_r * ss_r / d_r if d_r > 0 else 0.0)
    return max(ss * ss / den, 1.0) if den > 0 else float(max(n - 3, 1))


def pose_misfit_se(normals: np.ndarray, t: np.ndarray, axis: np.ndarray, psi: float) -> float:
    """The standard error of :func:`pose_misfit` alone, rad."""
    return pose_misfit(normals, t, axis, psi)[0]


def welch_dof(*parts: tuple[float, float]) -> float:
    """Welch–Satterthwaite degrees of freedom of a sum of independent variance estimates.

    ``parts`` are (standard error, degrees of freedom) pairs; the result is
    (Σ s²)² / Σ (s⁴/ν), infinite when every s is 0 or every ν infinite.
    """
    num = sum(se * se for se, _ in parts) ** 2
    den = sum(se ** 4 / nu for se, nu in parts if se > 0 and math.isfinite(nu))
    return num / den if den > 0 else math.inf


def t975(nu: float) -> float:
    """Student's t quantile t₀.₉₇₅,ν for ν degrees of freedom (ν rounded down, ≥ 1).

    Exact for ν = 1 (tan(0.475π)) and ν = 2 ((2p − 1)/√(2p(1 − p))); for ν ≥ 3 the
    Cornish–Fisher expansion in 1/ν to fourth order (Abramowitz & Stegun 26.7.5), within
    0.004 of the exact quantile at ν = 3 and 2·10⁻⁴ at ν = 5 (tests/test_estimate_registry.py
    checks it against scipy); ∞ gives 1.95996.
    """
    if not math.isfinite(nu):
        return Z95
    nu = max(1, math.floor(nu))
    if nu == 1:
        return math.tan(0.475 * math.pi)
    if nu == 2:
        return 0.95 / math.sqrt(2 * 0.975 * 0.025)
    z = Z95
    z2 = z * z
    g1 = (z2 + 1) * z / 4
    g2 = ((5 * z2 + 16) * z2 + 3) * z / 96
    g3 = (((3 * z2 + 19) * z2 + 17) * z2 - 15) * z / 384
    g4 = ((((79 * z2 + 776) * z2 + 1482) * z2 - 1920) * z2 - 945) * z / 92160
    return z + g1 / nu + g2 / nu**2 + g3 / nu**3 + g4 / nu**4


def model_estimate(normals: np.ndarray, t: np.ndarray, *, se_tilt: np.ndarray,
                   se_azimuth: np.ndarray, init: PrecessionFit | None = None,
                   weights: np.ndarray | None = None, loss: str = "soft_l1",
                   f_scale: float = 3.0, hac: bool = True) -> PrecessionFit:
    """Robust precession-model fit (:func:`coinvision.normals.model.fit_precession`).

    Initialised from ``init`` (e.g. the sign resolution's model) or from the plane fit and
    the mean angular step. Intervals: ψ ± 1.96·se_psi, ω ± 1.96·se_omega (Gauss–Newton, scaled
    by the robust reduced χ², raised to the time-correlated sandwich estimate where larger
    if ``hac``). If the fit from ``init`` fits badly (robust χ² scale > 10), a start from the
    plane fit competes and the better fit is kept.
    """
    nv, t = np.asarray(normals, float), np.asarray(t, float)
    if init is not None:
        start = (init.axis, init.psi, init.omega,
                 init.phase + init.omega * (float(np.mean(t)) - init.t_ref), float(np.mean(t)))
        # re-express the phase about the Ĝ₁ that fit_precession derives from the axis
        g1, g2 = axis_basis(np.asarray(init.axis, float))
        pred = init.predict(np.array([start[4]]))[0]
        start = (start[0], start[1], start[2], math.atan2(pred @ g2, pred @ g1), start[4])
    else:
        start = initial_guess(nv, t, weights=weights)
    fit = fit_precession(nv, t, se_tilt=se_tilt, se_azimuth=se_azimuth, init=start,
                         loss=loss, f_scale=f_scale, hac=hac)
    if init is not None and fit.scale2 > 10.0:
        alt = fit_precession(nv, t, se_tilt=se_tilt, se_azimuth=se_azimuth,
                             init=initial_guess(nv, t, weights=weights), loss=loss,
                             f_scale=f_scale, hac=hac)
        if alt.converged and alt.scale2 < fit.scale2:
            fit = alt
    return fit


def marker_angles(normals: np.ndarray, marker_uv: np.ndarray, face_uv: np.ndarray,
                  axis: np.ndarray) -> np.ndarray:
    """α: angle in the coin's plane from the projection of M̂ to the marker, rad, (n,).

    The marker's offset from the face centre in the image, (Δu, Δv), is (D_X, −D_Y)·s for its
    3-D offset D; D lies in the face's plane (D·N = 0), so D_Z = −(N_X D_X + N_Y D_Y)/N_Z. α is
    measured counter-clockwise about N from ê₁ = unit(M̂ − (M̂·N)N). The scale s cancels.
    """
    nv = np.asarray(normals, float)
    du = np.asarray(marker_uv, float) - np.asarray(face_uv, float)
    dx, dy = du[:, 0], -du[:, 1]
    dz = -(nv[:, 0] * dx + nv[:, 1] * dy) / nv[:, 2]
    d = np.column_stack([dx, dy, dz])
    m = np.asarray(axis, float)
    e1 = m[None, :] - (nv @ m)[:, None] * nv
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(nv, e1)
    return np.arctan2(np.einsum("ij,ij->i", d, e2), np.einsum("ij,ij->i", d, e1))


@dataclass(frozen=True)
class BerryEstimate:
    """ψ from the Berry phase (Theorem 4, docs/conventions.md §3): the slope of α(t) is −ω_pr.

    ``psi``, ``ci95`` rad; ``omega_pr`` rad/s and ``se_omega_pr``; ``n`` frames; ``t``, ``alpha``
    the unwrapped α(t) used.
    """

    psi: float
    ci95: tuple[float, float]
    omega_pr: float
    se_omega_pr: float
    n: int
    t: np.ndarray = field(repr=False)
    alpha: np.ndarray = field(repr=False)


def berry_estimate(t: np.ndarray, alpha: np.ndarray, *, omega_n: float, se_omega_n: float,
                   inertia_factor: float, psi_hint: float | None = None) -> BerryEstimate:
    """Straight-line fit of the unwrapped α(t); cos ψ = (ω_pr/ω_N)/(1 − I₁/I₃).

    α is unwrapped step by step about the rate predicted by ``psi_hint`` (only to choose the
    multiples of 2π; without a hint, about zero). The slope is fitted robustly (soft-L1 after
    an ordinary fit sets the residual scale); its standard error from the residual scatter.
    The interval of cos ψ (slope and ω_N errors in quadrature) maps to ψ through arccos.
    """
    t = np.asarray(t, float)
    a = np.asarray(alpha, float)
    if len(t) < 3 or len(a) != len(t):
        raise ValueError(f"need at least 3 marker angles with times, got {len(a)}")
    order = np.argsort(t)
    t, a = t[order], a[order]
    rate = 0.0 if psi_hint is None else -inertia_factor * math.cos(psi_hint) * omega_n
    un = np.empty_like(a)
    un[0] = a[0]
    for k in range(1, len(a)):
        pred = un[k - 1] + rate * (t[k] - t[k - 1])
        un[k] = pred + math.remainder(a[k] - pred, 2 * math.pi)
    tc = t - t.mean()
    slope, icpt = np.polyfit(tc, un, 1)
    r = un - (icpt + slope * tc)
    scale = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-6)
    icpt, slope = _soft_l1_line(tc, un, scale, (icpt, slope), f_scale=3.0)
    r = un - (icpt + slope * tc)
    inl = np.abs(r) <= 5 * scale
    n_in = int(inl.sum())
    s_r = float(np.sqrt(np.sum(r[inl] ** 2) / max(n_in - 2, 1)))
    se_slope = s_r / math.sqrt(max(float(np.sum((tc[inl] - tc[inl].mean()) ** 2)), 1e-30))
    omega_pr = -float(slope)
    cos_psi = omega_pr / omega_n / inertia_factor
    se_cos = math.hypot(se_slope / omega_n, omega_pr * se_omega_n / omega_n**2) / inertia_factor
    psi = math.acos(min(max(cos_psi, -1.0), 1.0))
    lo_c, hi_c = cos_psi - Z95 * se_cos, cos_psi + Z95 * se_cos
    ci = (math.acos(min(max(hi_c, -1.0), 1.0)), math.acos(min(max(lo_c, -1.0), 1.0)))
    return BerryEstimate(psi=psi, ci95=ci, omega_pr=omega_pr, se_omega_pr=float(se_slope),
                         n=len(t), t=t, alpha=un)


def _soft_l1_line(x: np.ndarray, y: np.ndarray, scale: float, start: tuple[float, float], *,
                  f_scale: float, max_iter: int = 100) -> tuple[float, float]:
    """Intercept and slope minimising Σ ρ(((y − b₀ − b₁x)/scale/f)²), ρ the soft-L1 loss
    2(√(1 + z) − 1) (scipy ``least_squares``' ``soft_l1``), by iteratively reweighted least
    squares (weights ρ'(z) = 1/√(1 + z)); the cost is convex, so its minimum is unique."""
    b = np.array(start, float)
    xd = np.column_stack([np.ones_like(x), x])
    for _ in range(max_iter):
        z = ((y - xd @ b) / (scale * f_scale)) ** 2
        w = 1.0 / np.sqrt(1.0 + z)
        xw = xd * w[:, None]
        new = np.linalg.solve(xw.T @ xd, xw.T @ y)
        done = bool(np.all(np.abs(new - b) <= 1e-13 * (np.abs(b) + scale)))
        b = new
        if done:
            break
    return float(b[0]), float(b[1])


@dataclass(frozen=True)
class UpDirection:
    """The up direction K (camera frame) from the centre's parabolic image track.

    ``up`` (3,) unit, Z = 0 (camera axis assumed horizontal); ``source`` "track" or
    "default" (image-up (0, 1, 0)); ``accel_px_s2`` the image acceleration (a_u, a_v) px/s²
    and its ``z`` significance; ``reason`` why the default was used.
    """

    up: np.ndarray
    source: str
    accel_px_s2: tuple[float, float] | None = None
    z: float = float("nan")
    reason: str = ""


def up_from_track(t: np.ndarray, centres_uv: np.ndarray, *, min_frames: int = 8,
                  min_z: float = 4.0) -> UpDirection:
    """Fit u(t), v(t) quadratics; K = −(a_u, −a_v, 0)/‖a‖ (gravity points down the track).

    Falls back to image-up (0, 1, 0) when there are fewer than ``min_frames`` centres or the
    acceleration is not significant (‖a‖ < ``min_z`` standard errors).
    """
    default = np.array([0.0, 1.0, 0.0])
    t = np.asarray(t, float)
    c = np.asarray(centres_uv, float)
    if len(t) < min_frames or np.ptp(t) <= 0:
        return UpDirection(default, "default", reason=f"only {len(t)} centres on the track")
    tc = (t - t.mean()) / np.ptp(t)
    x = np.column_stack([np.ones_like(tc), tc, tc * tc])
    coef, *_ = np.linalg.lstsq(x, c, rcond=None)
    r = c - x @ coef
    dof = max(len(t) - 3, 1)
    var = np.sum(r * r, axis=0) / dof
    xtx_inv = np.linalg.inv(x.T @ x)
    se2 = np.sqrt(np.maximum(var * xtx_inv[2, 2], 1e-30))
    acc = 2.0 * coef[2] / np.ptp(t) ** 2
    se_acc = 2.0 * se2 / np.ptp(t) ** 2
    norm = float(np.hypot(*acc))
    z = norm / float(np.hypot(*se_acc)) * math.sqrt(2.0)
    if not (norm > 0 and z >= min_z):
        return UpDirection(default, "default", (float(acc[0]), float(acc[1])), z,
                           reason=f"track acceleration not significant (z = {z:.1f})")
    up = np.array([-acc[0], acc[1], 0.0]) / norm
    return UpDirection(up, "track", (float(acc[0]), float(acc[1])), z)


def fit_tau(t: np.ndarray, normals: np.ndarray, up: np.ndarray, omega: float) -> dict[str, Any]:
    """Theorem-1* fit of τ(t) = N·K = A + B cos(ω t + θ₀') by linear least squares (ω fixed).

    Returns ``A``, ``B`` (≥ 0), ``omega`` (rad/s), ``phase`` (rad), ``rms``.
    """
    t = np.asarray(t, float)
    tau = np.asarray(normals, float) @ np.asarray(up, float)
    x = np.column_stack([np.ones_like(t), np.cos(omega * t), np.sin(omega * t)])
    coef, *_ = np.linalg.lstsq(x, tau, rcond=None)
    a, cc, ss = (float(v) for v in coef)
    rms = float(np.sqrt(np.mean((tau - x @ coef) ** 2)))
    return {"A": a, "B": math.hypot(cc, ss), "omega": float(omega),
            "phase": math.atan2(-ss, cc), "rms": rms}


def p_interval(psi_ci95: tuple[float, float]) -> tuple[float, float]:
    """The image of a ψ interval under p(ψ) (Theorem 2): [min p, max p] over the interval.

    p is 1 outside (π/4, 3π/4), decreasing on [π/4, π/2] to its minimum ½ at π/2 and
    symmetric about π/2, so the minimum is at the point of the interval nearest π/2 and the
    maximum at an end (a conservative ≥ 95% interval for p).
    """
    lo, hi = (min(max(float(v), 0.0), math.pi) for v in psi_ci95)
    lo, hi = min(lo, hi), max(lo, hi)
    p_lo = float(p_same_side(min(max(math.pi / 2, lo), hi)))
    p_hi = max(float(p_same_side(lo)), float(p_same_side(hi)))
    return p_lo, p_hi

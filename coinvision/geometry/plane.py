"""Plane fit to unit normals: the precession axis M̂ and ψ (docs/conventions.md §3, the paper's
§5.2).

Under torque-free motion the heads normal N(t) turns on a circle about the angular momentum
direction M̂: N·M̂ = cos ψ for all t. Minimising Σ w_k (N_k·m − d)² over unit m and d gives m
= the eigenvector of the smallest eigenvalue of the (weighted) covariance of the N_k and
d = m·mean(N_k); ψ = arccos d. The sign of m is fixed by the rotation sense: dN/dt = ω M̂ × N
with ω > 0, i.e. time-ordered normals turn counter-clockwise about M̂ (docs/conventions.md §3). That
makes
ψ ∈ [0, π] meaningful (ψ > π/2 ⇔ d < 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PlaneFit", "fit_plane"]

_DEGENERATE_EIG = 1e-12
"""The second-smallest covariance eigenvalue below which the normals do not span a plane."""


@dataclass(frozen=True)
class PlaneFit:
    """The plane N·M̂ = d fitted to unit normals (camera frame, docs/conventions.md §1).

    Parameters
    ----------
    axis : numpy.ndarray
        (3,) unit vector M̂, oriented so the normals turn counter-clockwise about it (or, with
        no times, so that d ≥ 0 — see ``orientation``).
    d : float
        Signed distance of the plane from the origin, = cos ψ.
    psi : float
        ψ = arccos(clip(d, −1, 1)), rad, in [0, π].
    rms : float
        Weighted RMS of the residuals N_k·M̂ − d (dimensionless, ≈ angular error in rad).
    n : int
        Number of normals used (with non-zero weight).
    orientation : str
        ``"rotation"``: M̂'s sign from the time-ordered rotation sense; ``"d>=0"``: no times
        given (or no net rotation), sign chosen so d ≥ 0, so ψ ≤ π/2 is then *assumed*.
    rotation : float
        Σ M̂·(N_k × N_{k+1}) over time-ordered neighbours (≥ 0 when oriented by rotation;
        NaN without times): the net turning, ≈ sin²ψ × total angle turned.
    """

    axis: np.ndarray
    d: float
    psi: float
    rms: float
    n: int
    orientation: str = "rotation"
    rotation: float = float("nan")


def fit_plane(normals: np.ndarray, *, times: np.ndarray | None = None,
              weights: np.ndarray | None = None) -> PlaneFit:
    """Fit the plane N·m = d to unit normals and orient m by their rotation sense.

    Parameters
    ----------
    normals : array_like, shape (n, 3)
        Unit normals (camera frame). n ≥ 3 with non-zero weight.
    times : array_like, shape (n,), optional, keyword-only
        Time of each normal, s. The normals are ordered by time and m is signed so that
        Σ m·(N_k × N_{k+1}) > 0 (counter-clockwise about M̂). Neighbours must be less than
        half a turn apart (ω_N·Δt < π), else the rotation sense aliases. Without times, m is
        signed so that d ≥ 0 (then ψ ≤ π/2 by assumption; ``orientation`` says which).
    weights : array_like, shape (n,), optional, keyword-only
        Non-negative weights (e.g. 1/σ² of each normal); zero-weight normals are ignored.

    Returns
    -------
    PlaneFit

    Raises
    ------
    ValueError
        Fewer than 3 normals, non-finite input, bad weights, or degenerate normals (all
        (nearly) identical or collinear: they do not determine a plane).
    """
    nv = np.asarray(normals, dtype=float)
    if nv.ndim != 2 or nv.shape[1] != 3:
        raise ValueError(f"normals must have shape (n, 3), got {nv.shape}")
    if not np.all(np.isfinite(nv)):
        raise ValueError("normals contain non-finite values")
    w = np.ones(len(nv)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(nv),) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("weights must be finite, non-negative, one per normal")
    t = None
    if times is not None:
        t = np.asarray(times, dtype=float)
        if t.shape != (len(nv),) or not np.all(np.isfinite(t)):
            raise ValueError("times must be finite, one per normal")
    keep = w > 0
    nv, w = nv[keep], w[keep]
    if t is not None:
        t = t[keep]
    if len(nv) < 3:
        raise ValueError(f"need at least 3 normals with non-zero weight, got {len(nv)}")
    wsum = float(w.sum())
    mean = (w[:, None] * nv).sum(axis=0) / wsum
    dev = nv - mean
    cov = (w[:, None, None] * dev[:, :, None] * dev[:, None, :]).sum(axis=0) / wsum
    evals, evecs = np.linalg.eigh(cov)
    if evals[1] < _DEGENERATE_EIG:
        raise ValueError("degenerate normals: they do not span a plane "
                         f"(covariance eigenvalues {evals.tolist()})")
    m = evecs[:, 0]
    orientation = "d>=0"
    rotation = float("nan")
    if t is not None:
        order = np.argsort(t, kind="stable")
        ns = nv[order]
        rotation = float(np.sum(np.cross(ns[:-1], ns[1:]) @ m))
        if rotation != 0.0:
            orientation = "rotation"
            if rotation < 0:
                m, rotation = -m, -rotation
    d = float(m @ mean)
    if orientation == "d>=0" and d < 0:
        m, d = -m, -d
    resid = nv @ m - d
    rms = float(np.sqrt(np.sum(w * resid * resid) / wsum))
    psi = float(np.arccos(np.clip(d, -1.0, 1.0)))
    return PlaneFit(axis=m, d=d, psi=psi, rms=rms, n=len(nv),
                    orientation=orientation, rotation=rotation)

"""The chance that the coin lands as it started (docs/conventions.md §4; the paper's Theorems 2 and
2*).

A coin caught by hand (no bounce) shows heads up when τ = N·K > 0 at the catch, K the up
direction. With a uniform random phase of the precession at the catch, the probability is the
fraction of a period with τ > 0. All angles in rad, in [0, π].
"""

from __future__ import annotations

import numpy as np

__all__ = ["p_same_side", "p_same_side_general"]


def _as_angle(x: np.ndarray | float, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    known = a[~np.isnan(a)]
    if np.any(known < 0.0) or np.any(known > np.pi):
        raise ValueError(f"{name} must lie in [0, pi]")
    return a


def _out(x: np.ndarray) -> np.ndarray | float:
    return float(x) if x.ndim == 0 else x


def p_same_side(psi: np.ndarray | float) -> np.ndarray | float:
    """p(ψ) of Theorem 2: the chance a coin started with N = K (heads up) lands heads up.

    p(ψ) = ½ + (1/π)·asin(cot² ψ) for π/4 < ψ < 3π/4, else 1. Symmetric (p(ψ) = p(π − ψ),
    computed on the folded angle min(ψ, π − ψ)); exactly 1 at π/4 and ½ at π/2.

    Parameters
    ----------
    psi : float or array_like
        ψ in [0, π], rad. NaN gives NaN.

    Raises
    ------
    ValueError
        A ψ (not NaN) outside [0, π], including ±inf.
    """
    a = _as_angle(psi, "psi")
    f = np.minimum(a, np.pi - a)
    with np.errstate(divide="ignore", invalid="ignore"):
        cot2 = np.square(np.cos(f) / np.sin(f))
        p = 0.5 + np.arcsin(np.minimum(cot2, 1.0)) / np.pi
    p = np.where(f <= np.pi / 4, 1.0, p)
    p = np.where(np.isnan(a), np.nan, p)
    return _out(np.asarray(p, dtype=float))


def p_same_side_general(psi: np.ndarray | float, phi: np.ndarray | float) -> np.ndarray | float:
    """p(ψ, φ) of Theorem 2*: the chance of landing as started when K is at φ from M̂.

    τ = A + B cos θ with A = cos ψ cos φ, B = sin ψ sin φ, θ uniform:
    p = ½ + (1/π)·asin(clip(A/B, −1, 1)) for B > 0 — 1 when A ≥ B, 0 when A ≤ −B. When
    B = 0 (ψ or φ ∈ {0, π}) τ = A is constant: p = 1 if A > 0, 0 if A < 0, ½ if A = 0.
    p(ψ, ψ) = p(ψ) (the coin starts with N = K).

    Parameters
    ----------
    psi, phi : float or array_like (broadcast)
        ψ = ∠(N, M̂) and φ = ∠(K, M̂), rad, in [0, π]. NaN gives NaN.

    Raises
    ------
    ValueError
        An angle (not NaN) outside [0, π], including ±inf.
    """
    a_psi = _as_angle(psi, "psi")
    a_phi = _as_angle(phi, "phi")
    a = np.cos(a_psi) * np.cos(a_phi)
    b = np.sin(a_psi) * np.sin(a_phi)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.clip(a / b, -1.0, 1.0)
        p = 0.5 + np.arcsin(ratio) / np.pi
    p = np.where(b > 0, p, np.where(a > 0, 1.0, np.where(a < 0, 0.0, 0.5)))
    p = np.where(np.isnan(a) | np.isnan(b), np.nan, p)
    return _out(np.asarray(p, dtype=float))

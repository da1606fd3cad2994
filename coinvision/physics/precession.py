"""Torque-free motion of the coin: precession of the normal and the Berry phase (docs/conventions.md
§3).

Units: angles in rad, angular velocities in rad/s, times in s. Vectors in any fixed
right-handed frame (the camera frame in this project).

The angular momentum M is fixed. The heads normal N turns about M̂ at ω_N = ‖M‖/I₁ keeping
N·M̂ = cos ψ (Theorem 1*); the coin spins about N, relative to the plane of (M̂, N), at
−ω_pr with ω_pr = (1/I₁ − 1/I₃)‖M‖ cos ψ, so ω_pr/ω_N = (1 − I₁/I₃) cos ψ.
"""

from __future__ import annotations

import numpy as np

from coinvision.physics.coin import US_HALF_DOLLAR, Coin

__all__ = [
    "berry_phase",
    "omega_ratio",
    "precession_basis",
    "precession_normals",
    "psi_from_omega_ratio",
    "tau_model",
]


def omega_ratio(psi: np.ndarray | float, coin: Coin = US_HALF_DOLLAR) -> np.ndarray | float:
    """ω_pr / ω_N = (1 − I₁/I₃)·cos ψ (dimensionless; ψ in rad)."""
    return coin.inertia_factor * np.cos(psi)


def psi_from_omega_ratio(ratio: np.ndarray | float, coin: Coin = US_HALF_DOLLAR, *,
                         clip: bool = False) -> np.ndarray | float:
    """ψ ∈ [0, π] (rad) from ω_pr/ω_N: ψ = arccos(ratio / (1 − I₁/I₃)).

    Parameters
    ----------
    ratio : float or array_like
        ω_pr / ω_N (signed: ω_pr < 0 when ψ > π/2).
    coin : Coin
        Its 1 − I₁/I₃ (0.49671 for the US half dollar).
    clip : bool, keyword-only
        Clip |ratio / (1 − I₁/I₃)| to 1 instead of raising (for noisy measurements).

    Raises
    ------
    ValueError
        |ratio| > 1 − I₁/I₃ (no ψ gives it) and ``clip`` is false.
    """
    x = np.asarray(ratio, dtype=float) / coin.inertia_factor
    if not clip and np.any(np.abs(x[np.isfinite(x)]) > 1.0):
        raise ValueError(f"|omega_pr/omega_N| must be <= 1 - I1/I3 = {coin.inertia_factor:.5f}")
    out = np.arccos(np.clip(x, -1.0, 1.0))
    return float(out) if out.ndim == 0 else out


def berry_phase(psi: np.ndarray | float, coin: Coin = US_HALF_DOLLAR) -> np.ndarray | float:
    """ΔA = −2π(1 − I₁/I₃)·cos ψ, rad (Theorem 4).

    The angle the coin turns about its normal, relative to the plane of (M̂, N), during one
    revolution of N about M̂ (≈ −π cos ψ for the half dollar). Equivalently −ω_pr·(2π/ω_N).
    """
    return -2.0 * np.pi * omega_ratio(psi, coin)


def precession_basis(axis: np.ndarray, ref: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A right-handed orthonormal frame (Ĝ₁, Ĝ₂, M̂) about the precession axis.

    Parameters
    ----------
    axis : array_like, shape (3,)
        M̂ (normalised here).
    ref : array_like, shape (3,), optional
        Ĝ₁ is the unit component of ``ref`` perpendicular to M̂. Default: the Z axis
        (0, 0, 1) — toward the viewer in the camera frame — unless |M̂_Z| > 0.9, then the
        X axis (1, 0, 0).

    Returns
    -------
    (G1, G2, M) : three (3,) unit vectors with G1 × G2 = M and G2 = M × G1.

    Raises
    ------
    ValueError
        Zero or non-finite ``axis``, or ``ref`` parallel to it.
    """
    m = np.asarray(axis, dtype=float)
    nm = float(np.linalg.norm(m))
    if m.shape != (3,) or not np.isfinite(nm) or nm == 0.0:
        raise ValueError(f"axis must be a non-zero finite 3-vector, got {axis!r}")
    m = m / nm
    if ref is None:
        r = np.array([0.0, 0.0, 1.0]) if abs(m[2]) <= 0.9 else np.array([1.0, 0.0, 0.0])
    else:
        r = np.asarray(ref, dtype=float)
    g1 = r - (r @ m) * m
    ng = float(np.linalg.norm(g1))
    if not np.isfinite(ng) or ng < 1e-12 * max(1.0, float(np.linalg.norm(r))):
        raise ValueError("ref must not be parallel to axis")
    g1 = g1 / ng
    g2 = np.cross(m, g1)
    return g1, g2, m


def precession_normals(t: np.ndarray | float, *, axis: np.ndarray, psi: float, omega_n: float,
                       phase: float = 0.0, ref: np.ndarray | None = None) -> np.ndarray:
    """The heads normal N(t) of Theorem 1*, shape (n, 3).

    N(t) = cos ψ·M̂ + sin ψ·(cos(ω_N t + θ₀)·Ĝ₁ + sin(ω_N t + θ₀)·Ĝ₂), with (Ĝ₁, Ĝ₂, M̂)
    from :func:`precession_basis` (right-handed), so dN/dt = ω_N M̂ × N: N turns
    counter-clockwise about M̂ for ω_N > 0.

    Parameters
    ----------
    t : float or array_like, shape (n,)
        Times, s.
    axis : array_like, shape (3,), keyword-only
        M̂, the direction of the angular momentum.
    psi : float
        Angle between N and M̂, rad, in [0, π].
    omega_n : float
        ω_N = ‖M‖/I₁, rad/s.
    phase : float
        θ₀, rad: at t = 0, N lies at angle θ₀ from Ĝ₁ toward Ĝ₂ about M̂.
    ref : array_like, shape (3,), optional
        Fixes Ĝ₁ (see :func:`precession_basis`).
    """
    g1, g2, m = precession_basis(axis, ref)
    ph = omega_n * np.atleast_1d(np.asarray(t, dtype=float)) + phase
    return (np.cos(psi) * m[None, :]
            + np.sin(psi) * (np.cos(ph)[:, None] * g1[None, :] + np.sin(ph)[:, None] * g2[None, :]))


def tau_model(t: np.ndarray | float, psi: float, phi: float, omega_n: float,
              phase: float) -> np.ndarray | float:
    """τ(t) = N(t)·K = A + B·cos(ω_N t + θ₀'), A = cos ψ cos φ, B = sin ψ sin φ (docs/conventions.md
    §3).

    Parameters
    ----------
    t : float or array_like
        Times, s.
    psi, phi : float
        ψ = ∠(N, M̂) and φ = ∠(K, M̂), rad, K the up direction.
    omega_n : float
        ω_N, rad/s.
    phase : float
        θ₀', rad: the phase of N about M̂ measured from the plane of (M̂, K).
    """
    a = np.cos(psi) * np.cos(phi)
    b = np.sin(psi) * np.sin(phi)
    return a + b * np.cos(omega_n * np.asarray(t, dtype=float) + phase)

"""p(ψ) (Theorem 2) and p(ψ, φ) (Theorem 2*) against direct integration of the precession."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import brentq

from coinvision.physics.precession import precession_basis, precession_normals
from coinvision.physics.probability import p_same_side, p_same_side_general


def _fraction_heads_up(psi: float, phi: float, *, n_grid: int = 721) -> float:
    """Fraction of one period with N(t)·K > 0, integrating the indicator exactly.

    N(t) from the precession model about a fixed axis, K at angle φ from M̂; τ's sign
    changes are bracketed on a grid and refined with brentq, then the positive lengths summed.
    """
    axis = np.array([0.2, -0.5, 0.8])
    g1, g2, m = precession_basis(axis)
    k = np.cos(phi) * m + np.sin(phi) * (np.cos(0.7) * g1 + np.sin(0.7) * g2)
    omega = 2 * np.pi * 38.0
    period = 2 * np.pi / omega

    def tau(t):
        return float(precession_normals(t, axis=axis, psi=psi, omega_n=omega,
                                        phase=0.3)[0] @ k)

    grid = np.linspace(0.0, period, n_grid)
    vals = precession_normals(grid, axis=axis, psi=psi, omega_n=omega, phase=0.3) @ k
    knots = [0.0]
    for i in range(n_grid - 1):
        if vals[i] == 0.0:
            knots.append(grid[i])
        elif vals[i] * vals[i + 1] < 0:
            knots.append(brentq(tau, grid[i], grid[i + 1], xtol=1e-16, rtol=1e-15))
    knots.append(period)
    total = 0.0
    for lo, hi in itertools.pairwise(knots):
        if hi > lo and tau(0.5 * (lo + hi)) > 0:
            total += hi - lo
    return total / period


GRID = np.linspace(0.0, np.pi, 13)


@pytest.mark.parametrize("psi", GRID)
def test_general_matches_direct_integration(psi):
    for phi in np.concatenate([GRID, [0.3, 1.3, 1.48, 2.2]]):
        a, b = np.cos(psi) * np.cos(phi), np.sin(psi) * np.sin(phi)
        if max(abs(a), abs(b)) < 1e-9:   # τ ≡ 0: the coin is exactly on edge, p undefined
            continue
        expected = _fraction_heads_up(psi, phi)
        assert p_same_side_general(psi, phi) == pytest.approx(expected, abs=1e-5), (psi, phi)


@pytest.mark.parametrize("psi, phi, value", [(1.48, 1.3, 0.508046), (2.0, 1.0, 0.405061),
                                             (1.0, 2.3, 0.305508)])
def test_guide_check_values(psi, phi, value):
    assert p_same_side_general(psi, phi) == pytest.approx(value, abs=5e-7)
    assert _fraction_heads_up(psi, phi) == pytest.approx(value, abs=5e-7)


def test_theorem2_boundaries_and_symmetry():
    assert p_same_side(np.pi / 2) == 0.5
    low = np.linspace(0.0, np.pi / 4, 50)
    np.testing.assert_array_equal(p_same_side(low), 1.0)
    np.testing.assert_array_equal(p_same_side(np.pi - low), 1.0)
    assert p_same_side(3 * np.pi / 4) == 1.0 and p_same_side(np.pi) == 1.0
    psi = np.linspace(0.0, np.pi, 1001)
    np.testing.assert_allclose(p_same_side(psi), p_same_side(np.pi - psi), atol=1e-14)
    mid = np.linspace(np.pi / 4, np.pi / 2, 400)[1:-1]
    assert np.all(np.diff(p_same_side(mid)) < 0)
    # continuous at π/4: no jump from the formula to 1
    assert p_same_side(np.pi / 4 + 1e-9) == pytest.approx(1.0, abs=1e-3)


def test_theorem2_matches_integration_and_diagonal():
    for psi in np.linspace(0.05, np.pi - 0.05, 23):
        assert p_same_side(psi) == pytest.approx(_fraction_heads_up(psi, psi), abs=1e-5)
        assert p_same_side_general(psi, psi) == pytest.approx(p_same_side(psi), abs=1e-14)


def test_general_degenerate_and_extremes():
    assert p_same_side_general(0.0, 0.3) == 1.0           # B = 0, A > 0
    assert p_same_side_general(0.0, 2.9) == 0.0           # B = 0, A < 0
    assert p_same_side_general(np.pi, 0.0) == 0.0         # N ≡ −M̂ and K = M̂: always tails
    assert p_same_side_general(0.2, 0.5) == 1.0           # A ≥ B
    assert p_same_side_general(0.2, np.pi - 0.5) == 0.0   # A ≤ −B
    assert p_same_side_general(np.pi / 2, np.pi / 2) == 0.5


def test_vectorised_nan_and_range():
    psi = np.array([[0.1, 1.0], [1.5, np.nan]])
    out = p_same_side_general(psi, 1.2)
    assert out.shape == (2, 2) and np.isnan(out[1, 1])
    assert out[0, 1] == p_same_side_general(1.0, 1.2)
    assert np.isnan(p_same_side(np.nan))
    assert isinstance(p_same_side(1.0), float)
    for bad in (-0.01, np.pi + 0.01, np.inf):
        with pytest.raises(ValueError):
            p_same_side(bad)
        with pytest.raises(ValueError):
            p_same_side_general(1.0, bad)

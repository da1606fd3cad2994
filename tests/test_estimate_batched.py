"""The batched (fast) estimation paths against their one-at-a-time reference computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.estimate.methods import bootstrap_plane_psi, plane_estimate
from coinvision.geometry.plane import fit_plane
from tests.tolerances import assert_within_se, rounding


def _loop_bootstrap(nv, w, axis, idx):
    """The reference: fit_plane on each resample (no times), signed to agree with ``axis``."""
    out = []
    for row in idx:
        try:
            b = fit_plane(nv[row], weights=w[row])
        except ValueError:
            continue
        d = b.d if b.axis @ axis >= 0 else -b.d
        out.append(math.acos(min(max(d, -1.0), 1.0)))
    return np.array(out)


@pytest.mark.parametrize("psi", [0.05, 0.6, math.pi / 2, 2.3, math.pi - 0.05])
def test_bootstrap_plane_psi_equals_fit_plane_per_resample(rng, psi):
    """Noisy circles from face-on-ish to ψ > π/2: each resample's ψ equals fit_plane's."""
    n = 40
    t = np.sort(rng.uniform(0, 0.1, n))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    nv = _circle(axis, psi, 2 * math.pi * 38 * t) + rng.normal(scale=0.01, size=(n, 3))
    nv /= np.linalg.norm(nv, axis=1)[:, None]
    w = rng.uniform(0.2, 3.0, n)
    full = fit_plane(nv, times=t, weights=w)
    idx = rng.integers(0, n, (200, n))
    got = bootstrap_plane_psi(nv, w, full.axis, idx)
    ref = _loop_bootstrap(nv, w, full.axis, idx)
    assert got.shape == ref.shape == (200,)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11)


def test_bootstrap_plane_psi_drops_what_fit_plane_rejects(rng):
    """Zero weights and resamples of fewer than 3 distinct weighted normals are left out."""
    n = 12
    nv = _circle(np.array([0.0, 0.0, 1.0]), 1.0, np.linspace(0, 5, n))
    w = np.ones(n)
    w[:6] = 0.0
    idx = rng.integers(0, n, (300, n))
    idx[:20, :] = 7  # one frame only: degenerate
    idx[20:40, ::2], idx[20:40, 1::2] = 8, 9  # two frames: no plane
    idx[40:60, :9] = rng.integers(0, 6, (20, 9))  # mostly zero weights
    full = fit_plane(nv, weights=w)
    got = bootstrap_plane_psi(nv, w, full.axis, idx)
    ref = _loop_bootstrap(nv, w, full.axis, idx)
    assert len(ref) < 260
    assert got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11)


def test_plane_estimate_interval_is_the_loop_percentile(rng):
    """plane_estimate's interval = percentiles of the per-resample fits of the same draws."""
    n = 60
    t = np.sort(rng.uniform(0, 0.15, n))
    nv = _circle(np.array([0.3, 0.5, 0.81]), 1.2, 240 * t) + rng.normal(scale=0.003,
                                                                           size=(n, 3))
    nv /= np.linalg.norm(nv, axis=1)[:, None]
    w = rng.uniform(0.5, 2.0, n)
    est = plane_estimate(nv, t, weights=w, n_boot=300, seed=5)
    idx = np.random.default_rng(5).integers(0, n, (300, n))
    ref = _loop_bootstrap(nv, w, fit_plane(nv, times=t, weights=w).axis, idx)
    np.testing.assert_allclose(est.boot, ref, rtol=0, atol=1e-11)
    np.testing.assert_allclose(est.ci95, np.percentile(ref, [2.5, 97.5]), rtol=0, atol=1e-11)


def _circle(axis, psi, phase):
    """Unit normals at angle ψ from ``axis`` with the given phases (an independent build)."""
    axis = axis / np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return (math.cos(psi) * axis
            + math.sin(psi) * (np.cos(phase)[:, None] * e1 + np.sin(phase)[:, None] * e2))


@pytest.mark.parametrize("n_out", [0, 3, 10])
def test_soft_l1_line_equals_scipy_least_squares(rng, n_out):
    """The Berry-phase slope fit (IRLS) reaches scipy's soft-L1 minimum."""
    from scipy.optimize import least_squares

    from coinvision.estimate.methods import _soft_l1_line

    x = np.sort(rng.uniform(-0.08, 0.08, 60))
    y = 0.3 - 110.0 * x + rng.normal(scale=0.01, size=60)
    y[rng.choice(60, n_out, replace=False)] += rng.uniform(-1, 1, n_out)
    scale = 0.012
    start = tuple(np.polyfit(x, y, 1)[::-1])
    got = _soft_l1_line(x, y, scale, start, f_scale=3.0)
    ref = least_squares(lambda b: (y - b[0] - b[1] * x) / scale, start, loss="soft_l1",
                        f_scale=3.0, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    # Two converged optimisers of one convex cost: IRLS converges linearly and stops on a
    # relative step of 1e-13, so it sits a few 1e-8 se from the minimum (a slope of ~110
    # moves ~1e-9 absolute between machines); 1e-6 of the parameters' standard error (noise
    # `scale`) is far below anything that matters and far above where a wrong loss, weight
    # or minimum would put it.
    xd = np.column_stack([np.ones_like(x), x])
    se = scale * np.sqrt(np.diag(np.linalg.inv(xd.T @ xd)))
    assert_within_se(got, ref, se, 1e-6, what="IRLS vs least_squares")

    def cost(b):  # Σ ρ(z), ρ(z) = 2(√(1+z) − 1) written without cancellation
        z = ((y - b[0] - b[1] * x) / (scale * 3.0)) ** 2
        return float(np.sum(2.0 * z / (np.sqrt(1.0 + z) + 1.0)))

    # at one minimum the costs differ only at second order (≲ 1e-13 relative at 1e-6 se):
    # IRLS's cost is not above scipy's beyond the rounding of a 60-term sum
    assert cost(got) <= cost(ref) * (1.0 + rounding(60.0))


@pytest.mark.parametrize("spectrum", [(1e-6, 0.19, 0.2), (1e-3, 0.1, 0.4), (0.1, 0.11, 0.3),
                                      (0.0, 0.0, 0.5), (0.2, 0.2, 0.2)])
def test_smallest_eigvecs_match_eigh(rng, spectrum):
    """Well separated (a circle of normals), close (the fall-back), rank 1, isotropic."""
    from coinvision.estimate.methods import _smallest_eigvecs

    q = np.linalg.qr(rng.normal(size=(50, 3, 3)))[0]
    cov = np.einsum("bij,j,bkj->bik", q, np.array(spectrum), q)
    v, lam2 = _smallest_eigvecs(cov, q[0, :, 0] + 0.1)
    evals, evecs = np.linalg.eigh(cov)
    # λ₂ is a root of a quadratic: at a double root it carries √ε of the trace (it only
    # meets the degeneracy threshold 1e-12); a separate root is exact to rounding
    sep = min(spectrum[2] - spectrum[1], spectrum[1] - spectrum[0])
    tol = 1e-14 if sep > 1e-3 else 3e-8 * sum(spectrum)
    np.testing.assert_allclose(lam2, evals[:, 1], rtol=0, atol=tol)
    if spectrum[1] - spectrum[0] > 1e-3:  # the vector is defined
        np.testing.assert_allclose(np.abs(np.sum(v * evecs[:, :, 0], axis=1)), 1.0, atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)

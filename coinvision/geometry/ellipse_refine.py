"""The orthogonal-distance (maximum-likelihood) refinement of one ellipse fit: the Python side
of the compiled refinement kernel :func:`coinvision.geometry.ellipse_kernels._odr` (with its
Levenberg–Marquardt rule, ``RULE_LM``), and the exact orthogonal distances' Gram matrix at
given parameters (the kernel's evaluation alone). Private to
:mod:`coinvision.geometry.ellipse`; many fits at once: :mod:`coinvision.geometry.ellipse_batch`
(the same kernel). Conventions: ``docs/conventions.md`` §1.
"""

from __future__ import annotations

import numpy as np

from coinvision.geometry.ellipse_kernels import (  # noqa: F401  (re-exported)
    FAILED,
    NOT_CONVERGED,
    NOT_FINITE,
    OK,
    RULE_BATCH,
    RULE_LM,
    _odr,
)
from coinvision.geometry.ellipse_model import EllipseFitConfig


def _one_set(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 2) contiguous points and the offsets of them as one set, from (2, n) rows u, v."""
    pts = np.ascontiguousarray(np.asarray(xy, dtype=float).reshape(2, -1).T)
    return pts, np.array([0, pts.shape[0]], np.int64)


def _evaluate(xy: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The 6×6 Gram matrix of [J | r] (exact orthogonal distances) of points ``xy`` (2, n)
    at ellipse p = (cx, cy, a, b, θ): JᵀJ = G[:5, :5], Jᵀr = G[:5, 5], SSR = G[5, 5]."""
    pts, off = _one_set(xy)
    _, G, _, _ = _odr(pts, off, np.asarray(p, dtype=float).reshape(1, 5), np.zeros(1, np.int64),
                   RULE_LM, 0.0, 0.0, 0, False)
    return G[0]


def _refine(xy: np.ndarray, p0: np.ndarray, cfg: EllipseFitConfig
            ) -> tuple[np.ndarray, float, np.ndarray] | str:
    """Levenberg–Marquardt (``RULE_LM``) on the orthogonal distances of points ``xy``
    (2, n; normalised coordinates) from the start p0 = (cx, cy, a, b, θ): (p, SSR, JᵀJ) at
    the stop (p's axes possibly unordered), or the reason it failed."""
    pts, off = _one_set(xy)
    q, G, _, st = _odr(pts, off, np.asarray(p0, dtype=float).reshape(1, 5), np.ones(1, np.int64),
                    RULE_LM, float(cfg.lm_lambda), float(cfg.step_tol), int(cfg.max_iter),
                    bool(cfg.predict_stop))
    if st[0] == NOT_FINITE:
        return "non-finite residuals at the direct fit"
    if st[0] != OK:
        return f"refinement did not converge in {cfg.max_iter} iterations"
    return q[0], float(G[0, 5, 5]), G[0, :5, :5].copy()

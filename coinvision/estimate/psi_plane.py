"""ψ by the paper's plane fit (§5.2; ``docs/conventions.md`` §3), registered as ``plane``.

The interval is the bootstrap over frames widened by the toss's pose-misfit term
(:func:`coinvision.estimate.methods.pose_misfit_se`).
"""

from __future__ import annotations

import math

from coinvision.estimate.methods import Z95, plane_estimate, pose_misfit_se
from coinvision.estimate.registry import EstimatorInputs, PsiEstimate, register_estimator

__all__ = ["plane"]


@register_estimator("plane")
def plane(x: EstimatorInputs) -> PsiEstimate:
    """The plane fit ψ = arccos d, bootstrap interval widened by the pose-misfit term."""
    cfg = x.config
    pl = plane_estimate(x.normals, x.t, weights=x.weights, n_boot=cfg.n_boot, seed=cfg.seed)
    lo, hi = pl.ci95
    if all(math.isfinite(v) for v in pl.ci95):
        widen = Z95 * pose_misfit_se(x.normals, x.t, pl.axis, pl.psi)
        lo = max(0.0, pl.psi - math.hypot(pl.psi - lo, widen))
        hi = min(math.pi, pl.psi + math.hypot(hi - pl.psi, widen))
    return PsiEstimate(name="plane", psi=pl.psi, ci95=(lo, hi), axis=pl.axis, ok=True,
                       se=(hi - lo) / (2 * Z95), detail=pl)

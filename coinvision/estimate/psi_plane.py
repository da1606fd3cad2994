"""ψ by the paper's plane fit (§5.2; ``docs/conventions.md`` §3), registered as ``plane``.

The interval is the bootstrap over frames widened by the toss's pose-misfit term
(:func:`coinvision.estimate.methods.pose_misfit`): each side's standard error and the term in
quadrature, times Student's t₀.₉₇₅ with the Welch–Satterthwaite degrees of freedom (the
bootstrap's: frames − 3; the term's: those of the frames' spread,
:func:`coinvision.estimate.methods.spread_dof`).
"""

from __future__ import annotations

import math

from coinvision.estimate.methods import Z95, plane_estimate, pose_misfit, t975, welch_dof
from coinvision.estimate.registry import EstimatorInputs, PsiEstimate, register_estimator

__all__ = ["plane"]


@register_estimator("plane")
def plane(x: EstimatorInputs) -> PsiEstimate:
    """The plane fit ψ = arccos d, bootstrap interval widened by the pose-misfit term."""
    cfg = x.config
    pl = plane_estimate(x.normals, x.t, weights=x.weights, n_boot=cfg.n_boot, seed=cfg.seed)
    lo, hi = pl.ci95
    k = Z95
    if all(math.isfinite(v) for v in pl.ci95):
        se_lo, se_hi = (pl.psi - lo) / Z95, (hi - pl.psi) / Z95  # the bootstrap's, per side
        se_p, dof_p = pose_misfit(x.normals, x.t, pl.axis, pl.psi)
        k = t975(welch_dof((0.5 * (se_lo + se_hi), max(len(x.t) - 3, 1)), (se_p, dof_p)))
        lo = max(0.0, pl.psi - k * math.hypot(se_lo, se_p))
        hi = min(math.pi, pl.psi + k * math.hypot(se_hi, se_p))
    return PsiEstimate(name="plane", psi=pl.psi, ci95=(lo, hi), axis=pl.axis, ok=True,
                       se=(hi - lo) / (2 * k), detail=pl)

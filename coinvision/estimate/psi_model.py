"""ψ by the robust fit of the precession model N(t) (Theorem 1*; ``docs/conventions.md``
§3), registered as ``model``; it also gives ω_N.

The interval: the fit's standard error (Gauss–Newton, robust χ² scale, time-correlated
sandwich) and the toss's pose-misfit term
(:func:`coinvision.estimate.methods.pose_misfit_se`) in quadrature.
"""

from __future__ import annotations

import math

import numpy as np

from coinvision.estimate.methods import Z95, model_estimate, pose_misfit_se
from coinvision.estimate.registry import EstimatorInputs, PsiEstimate, register_estimator

__all__ = ["model"]


@register_estimator("model")
def model(x: EstimatorInputs) -> PsiEstimate:
    """The precession-model fit; ``ok`` only when it converged with a finite error."""
    cfg = x.config
    warnings: list[str] = []
    fit = None
    try:
        fit = model_estimate(x.normals, x.t, se_tilt=x.se_tilt, se_azimuth=x.se_azimuth,
                             init=x.signs.model, weights=x.weights, loss=cfg.loss,
                             f_scale=cfg.f_scale)
        if not (fit.converged and math.isfinite(fit.se_psi)):
            warnings.append("model fit did not converge")
    except (ValueError, np.linalg.LinAlgError) as exc:
        warnings.append(f"model fit failed: {exc}")
    if fit is None:
        return PsiEstimate(name="model", psi=math.nan, ci95=None, axis=None, ok=False,
                           warnings=tuple(warnings))
    ok = fit.converged and math.isfinite(fit.se_psi)
    se = math.hypot(fit.se_psi, pose_misfit_se(x.normals, x.t, fit.axis, fit.psi)) if ok \
        else math.nan
    ci = (max(0.0, fit.psi - Z95 * se), min(math.pi, fit.psi + Z95 * se)) if ok else None
    return PsiEstimate(name="model", psi=fit.psi, ci95=ci, axis=fit.axis, ok=ok,
                       warnings=tuple(warnings), se=se, detail=fit)

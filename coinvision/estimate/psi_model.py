"""ψ by the robust fit of the precession model N(t) (Theorem 1*; ``docs/conventions.md``
§3), registered as ``model``; it also gives ω_N.

The interval: the fit's standard error (Gauss–Newton, robust χ² scale, time-correlated
sandwich) and the toss's pose-misfit term (:func:`coinvision.estimate.methods.pose_misfit`)
in quadrature, times Student's t₀.₉₇₅ with the Welch–Satterthwaite degrees of freedom (the
fit's: frames − 5; the term's: those of the frames' spread,
:func:`coinvision.estimate.methods.spread_dof`).
"""

from __future__ import annotations

import math

import numpy as np

from coinvision.estimate.methods import model_estimate, pose_misfit, t975, welch_dof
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
    se, ci = math.nan, None
    if ok:
        se_p, dof_p = pose_misfit(x.normals, x.t, fit.axis, fit.psi)
        se = math.hypot(fit.se_psi, se_p)
        k = t975(welch_dof((fit.se_psi, max(len(x.t) - 5, 1)), (se_p, dof_p)))
        ci = (max(0.0, fit.psi - k * se), min(math.pi, fit.psi + k * se))
    return PsiEstimate(name="model", psi=fit.psi, ci95=ci, axis=fit.axis, ok=ok,
                       warnings=tuple(warnings), se=se, detail=fit)

"""ψ from the Berry phase of the painted marker (Theorem 4; ``docs/conventions.md`` §3),
registered as ``berry``.

Needs the model fit (its ω_N, M̂ and ψ, to unwrap α(t)) and enough marker frames with the
face usable (N_Z above ``EstimateConfig.berry_min_nz``). The interval comes from the scatter
of α(t) about its straight line and ω_N's error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from coinvision.estimate.methods import Z95, berry_estimate, marker_angles
from coinvision.estimate.registry import EstimatorInputs, PsiEstimate, register_estimator
from coinvision.measure.types import FrameMeasurement

__all__ = ["berry"]


def _markers(measurements: Sequence[FrameMeasurement]) -> dict[int, tuple[float, float]]:
    return {int(m.frame): m.marker_uv for m in measurements
            if m.marker_uv is not None and m.heads_visible}


@register_estimator("berry")
def berry(x: EstimatorInputs) -> PsiEstimate:
    """The Berry-phase ψ; not ``ok`` without the model fit or enough marker frames."""
    cfg = x.config
    model = x.earlier.get("model")
    markers = _markers(x.measurements)
    mk = [(f, n_k) for f, n_k in zip(x.frames, x.normals) if f.frame in markers
          and n_k[2] > cfg.berry_min_nz]
    none = PsiEstimate(name="berry", psi=math.nan, ci95=None, axis=None, ok=False)
    if not (len(mk) >= cfg.berry_min_frames and model is not None and model.ok):
        if markers:
            return PsiEstimate(name="berry", psi=math.nan, ci95=None, axis=None, ok=False,
                               warnings=(f"Berry phase: only {len(mk)} marker frames with the "
                                         f"face usable (need {cfg.berry_min_frames})",))
        return none
    fit = model.detail
    face_uv = []
    for f, n_k in mk:
        if f.source == "inner" and f.face_centre_uv is not None:
            face_uv.append(f.face_centre_uv)
        else:  # rim centre + (h/2)·s·(N_X, −N_Y)
            off = 0.5 * x.meta.coin_thickness_mm * f.scale
            face_uv.append((f.centre_uv[0] + off * n_k[0], f.centre_uv[1] - off * n_k[1]))
    n_m = np.array([n_k for _, n_k in mk])
    alpha = marker_angles(n_m, np.array([markers[f.frame] for f, _ in mk]), np.array(face_uv),
                          fit.axis)
    b = berry_estimate(np.array([f.t for f, _ in mk]), alpha, omega_n=fit.omega,
                       se_omega_n=fit.se_omega, inertia_factor=x.meta.coin.inertia_factor,
                       psi_hint=fit.psi)
    return PsiEstimate(name="berry", psi=b.psi, ci95=b.ci95, axis=fit.axis, ok=True,
                       se=(b.ci95[1] - b.ci95[0]) / (2 * Z95), detail=b)

"""One toss, measurements → ψ with its interval, ω_N, φ, p: :func:`estimate_toss`.

Steps: candidates per frame (:mod:`coinvision.normals.candidates`), sign resolution
(:mod:`coinvision.normals.signs`), then on the kept frames the plane fit (bootstrap interval),
the robust precession-model fit (Jacobian interval, gives ω_N), the Berry phase from the
marker (where seen), the up direction K from the centre's track, φ = ∠(K, M̂), τ(t) = N·K
with its Theorem-1* fit, p(ψ) with its interval and p(ψ, φ).

Choice of ``psi`` (``psi_method = "auto"``): the model fit when it converged and agrees with
the plane fit (|Δψ| ≤ ``agree_z``·√(se_model² + se_plane²) + ``agree_tol``) or, failing that,
with the independent Berry-phase estimate (the same test); else the plane fit (with a
warning). Conventions: camera frame (GUIDE §1), rad, rad/s, s; ψ ∈ [0, π] about M̂
oriented by the rotation sense (GUIDE §3).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from coinvision.camera.pairs import PerspectiveConfig
from coinvision.camera.pinhole import PinholeCamera
from coinvision.errors import AnalysisError
from coinvision.estimate.methods import (
    Z95,
    berry_estimate,
    fit_tau,
    marker_angles,
    model_estimate,
    p_interval,
    plane_estimate,
    up_from_track,
)
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import NormalsConfig, normals_for_toss
from coinvision.normals.perspective import perspective_normals_for_toss
from coinvision.normals.signs import SignsConfig, resolve_signs
from coinvision.physics.probability import p_same_side, p_same_side_general

__all__ = ["EstimateConfig", "TossEstimate", "estimate_toss"]

log = logging.getLogger(__name__)

PSI_METHODS = ("auto", "model", "plane", "berry")


@dataclass(frozen=True)
class EstimateConfig:
    """Settings of the estimate stage (keyword-only).

    Parameters
    ----------
    psi_method : {"auto", "model", "plane", "berry"}
        Which estimate is reported as ``psi`` (auto: see the module docstring).
    n_boot : int
        Bootstrap resamples of the plane fit.
    seed : int
        Seed of the bootstrap.
    agree_z, agree_tol : float
        Agreement rule between the estimates (σ multiple and absolute slack, rad).
    min_frames : int
        Fewer usable (non-edge-on) or kept frames raise AnalysisError.
    berry_min_frames : int
        Fewest marker frames for the Berry estimate.
    berry_min_nz : float
        Marker frames need N_Z above this (the face's plane is ill-conditioned edge-on).
    gravity_min_frames, gravity_z : int, float
        The centre track must have this many frames and a significant acceleration.
    psi_systematic_se : float
        Systematic standard error of ψ, rad, added in quadrature to the model and plane
        fits' statistical ones: the per-frame normals share a pose-dependent bias of a few
        hundredths of a degree (the blur's pull on curved edges; measured against the
        renderer's truth, ``pipelines/studies/accuracy.py``) that no average over frames
        removes; 0: statistical intervals only.
    loss, f_scale : str, float
        Robust loss of the model fit.
    """

    psi_method: str = "auto"
    n_boot: int = 1000
    seed: int = 0
    agree_z: float = 3.0
    agree_tol: float = 0.005
    min_frames: int = 5
    berry_min_frames: int = 8
    berry_min_nz: float = 0.25
    gravity_min_frames: int = 8
    gravity_z: float = 4.0
    loss: str = "soft_l1"
    f_scale: float = 3.0
    psi_systematic_se: float = 0.0005

    def __post_init__(self) -> None:
        if not self.psi_systematic_se >= 0:
            raise ValueError("EstimateConfig.psi_systematic_se must be >= 0")
        if self.psi_method not in PSI_METHODS:
            raise ValueError(f"EstimateConfig.psi_method must be one of {PSI_METHODS}, "
                             f"got {self.psi_method!r}")


@dataclass(frozen=True)
class TossEstimate:
    """Everything the summary and the report need about one toss (rad, rad/s, rev/s, s).

    ``psi`` ∈ [0, π] with ``psi_ci95`` (lo, hi) and ``psi_method``; ``psi_folded`` =
    min(ψ, π − ψ); per method ``psi_plane``/``psi_model``/``psi_berry`` (None if not
    available) with ``_ci95``; ``omega_n`` rad/s and ``omega_n_rev_s`` with intervals;
    ``axis`` M̂ (camera frame); ``up`` K and ``up_source``; ``phi`` = ∠(K, M̂); ``p`` = p(ψ),
    ``p_ci95``; ``p_psi_phi`` = p(ψ, φ); ``tau`` the τ(t) fit (A, B, omega, phase, rms,
    A_expected, B_expected); ``agreement`` text and numbers; ``frames_used``;
    ``sign_resolution`` (dict); per frame (time order): ``frames``, ``t``, ``chosen_index``
    (−1: none), ``normals`` (n, 3; NaN: none), ``raw_normals`` (candidate 0 before
    resolution), ``used``; ``warnings``.
    """

    psi: float
    psi_folded: float
    psi_ci95: tuple[float, float]
    psi_method: str
    psi_plane: float
    psi_plane_ci95: tuple[float, float]
    psi_model: float | None
    psi_model_ci95: tuple[float, float] | None
    psi_berry: float | None
    psi_berry_ci95: tuple[float, float] | None
    omega_n: float | None
    omega_n_ci95: tuple[float, float] | None
    omega_n_rev_s: float | None
    omega_n_rev_s_ci95: tuple[float, float] | None
    axis: tuple[float, float, float]
    up: tuple[float, float, float]
    up_source: str
    phi: float
    p: float
    p_ci95: tuple[float, float]
    p_psi_phi: float
    tau: dict[str, float]
    agreement: dict[str, Any]
    frames_used: int
    frames_total: int
    sign_resolution: dict[str, Any]
    frames: np.ndarray = field(repr=False)
    t: np.ndarray = field(repr=False)
    chosen_index: np.ndarray = field(repr=False)
    normals: np.ndarray = field(repr=False)
    raw_normals: np.ndarray = field(repr=False)
    used: np.ndarray = field(repr=False)
    warnings: tuple[str, ...] = ()

    def summary_fields(self) -> dict[str, Any]:
        """The summary.json fields this stage provides (JSON-able)."""
        def tup(x: Any) -> Any:
            return None if x is None else [float(v) for v in x]
        return {
            "frames_used": self.frames_used, "psi": self.psi, "psi_folded": self.psi_folded,
            "psi_ci95": tup(self.psi_ci95), "psi_method": self.psi_method,
            "psi_plane": self.psi_plane, "psi_plane_ci95": tup(self.psi_plane_ci95),
            "psi_model": self.psi_model, "psi_model_ci95": tup(self.psi_model_ci95),
            "psi_berry": self.psi_berry, "psi_berry_ci95": tup(self.psi_berry_ci95),
            "agreement": self.agreement, "omega_n_rev_s": self.omega_n_rev_s,
            "omega_n_rev_s_ci95": tup(self.omega_n_rev_s_ci95), "phi": self.phi,
            "up": tup(self.up), "up_source": self.up_source, "axis": tup(self.axis),
            "p": self.p, "p_ci95": tup(self.p_ci95), "p_psi_phi": self.p_psi_phi,
            "tau": dict(self.tau), "sign_resolution": self.sign_resolution,
            "warnings": list(self.warnings),
        }


def _ci(x: float, se: float, lo: float = 0.0, hi: float = math.pi) -> tuple[float, float]:
    return (max(lo, x - Z95 * se), min(hi, x + Z95 * se))


def estimate_toss(measurements: Sequence[FrameMeasurement], meta: TossMeta | None = None, *,
                  config: EstimateConfig | None = None, signs: str = "global",
                  normals_config: NormalsConfig | None = None,
                  signs_config: SignsConfig | None = None,
                  camera: PinholeCamera | None = None,
                  perspective_config: PerspectiveConfig | None = None) -> TossEstimate:
    """ψ (three ways, with 95% intervals), ω_N, φ and p for one toss.

    Parameters
    ----------
    measurements : sequence of FrameMeasurement
        The measure stage's output (any order).
    meta : TossMeta, optional
        Coin dimensions, inner_disk_ratio (default: US half dollar).
    config : EstimateConfig, optional, keyword-only
    signs : {"global", "paper2007"}, keyword-only
        Sign resolution method.
    normals_config, signs_config : optional, keyword-only
        Settings of the normals stage and the sign resolution.
    camera, perspective_config : optional, keyword-only
        A pinhole camera (issue 7): the candidates are then the perspective poses
        (:func:`coinvision.normals.perspective.perspective_normals_for_toss`, same 4-row
        layout, tilt fixed by the concentric pair where seen); None: orthographic.

    Returns
    -------
    TossEstimate

    Raises
    ------
    AnalysisError
        Fewer than ``min_frames`` usable frames (or all edge-on), or kept after sign
        resolution; the message is one line.
    """
    cfg = config or EstimateConfig()
    meta = meta or TossMeta()
    coin = meta.coin
    warnings: list[str] = []
    fns = normals_for_toss(measurements, meta, config=normals_config)
    if camera is not None:
        fns = perspective_normals_for_toss(fns, measurements, camera, meta,
                                           config=perspective_config or PerspectiveConfig())
    with_c = [f for f in fns if f.has_candidates]
    not_edge = [f for f in with_c if "edge_on" not in f.flags]
    if len(not_edge) < cfg.min_frames:
        why = (f"all {len(with_c)} frames with a fitted ellipse are edge-on" if with_c
               and not not_edge else
               f"only {len(not_edge)} usable frames (not edge-on) of {len(fns)}; need "
               f"{cfg.min_frames}")
        raise AnalysisError(f"too few usable frames: {why}")
    sr = resolve_signs(fns, method=signs, config=signs_config)
    kept = sr.kept.copy()
    if kept.sum() < cfg.min_frames:
        raise AnalysisError(f"too few frames kept after sign resolution: {int(kept.sum())} of "
                            f"{len(fns)}; need {cfg.min_frames}")
    by_frame = {f.frame: f for f in fns}
    fk = [by_frame[int(fr)] for fr in sr.frames[kept]]
    nv = sr.normals[kept]
    t = sr.t[kept]
    se = np.array([f.se for f in fk])
    se_t = np.array([f.se_tilt for f in fk])
    se_a = np.array([f.se_azimuth for f in fk])
    w = 1.0 / np.maximum(se, 1e-6) ** 2
    for u in sr.unresolved:
        warnings.append(f"sign resolution: {u}")
    # plane fit
    plane = plane_estimate(nv, t, weights=w, n_boot=cfg.n_boot, seed=cfg.seed)
    sys2 = cfg.psi_systematic_se ** 2
    if sys2 > 0 and all(math.isfinite(v) for v in plane.ci95):
        lo, hi = plane.ci95
        widen = Z95 * cfg.psi_systematic_se
        plane = replace(plane, ci95=(max(0.0, plane.psi - math.hypot(plane.psi - lo, widen)),
                                     min(math.pi, plane.psi + math.hypot(hi - plane.psi, widen))))
    se_plane = (plane.ci95[1] - plane.ci95[0]) / (2 * Z95)
    # model fit
    model = None
    try:
        model = model_estimate(nv, t, se_tilt=se_t, se_azimuth=se_a, init=sr.model, weights=w,
                               loss=cfg.loss, f_scale=cfg.f_scale)
        if not (model.converged and math.isfinite(model.se_psi)):
            warnings.append("model fit did not converge")
    except (ValueError, np.linalg.LinAlgError) as exc:
        warnings.append(f"model fit failed: {exc}")
    model_ok = model is not None and model.converged and math.isfinite(model.se_psi)
    psi_model = model.psi if model is not None else None
    se_model = math.sqrt(model.se_psi ** 2 + sys2) if model_ok else math.nan
    psi_model_ci = _ci(model.psi, se_model) if model_ok else None
    omega = model.omega if model is not None else None
    omega_ci = ((model.omega - Z95 * model.se_omega, model.omega + Z95 * model.se_omega)
                if model_ok else None)
    # Berry phase
    berry = None
    axis_for_berry = model.axis if model is not None else plane.axis
    markers = _markers(measurements)
    mk = [(f, n_k) for f, n_k in zip(fk, nv) if f.frame in markers
          and n_k[2] > cfg.berry_min_nz]
    if len(mk) >= cfg.berry_min_frames and omega is not None and model_ok:
        face_uv = []
        for f, n_k in mk:
            if f.source == "inner" and f.face_centre_uv is not None:
                face_uv.append(f.face_centre_uv)
            else:  # rim centre + (h/2)·s·(N_X, −N_Y)
                off = 0.5 * meta.coin_thickness_mm * f.scale
                face_uv.append((f.centre_uv[0] + off * n_k[0], f.centre_uv[1] - off * n_k[1]))
        n_m = np.array([n_k for _, n_k in mk])
        alpha = marker_angles(n_m, np.array([markers[f.frame] for f, _ in mk]),
                              np.array(face_uv), axis_for_berry)
        berry = berry_estimate(np.array([f.t for f, _ in mk]), alpha, omega_n=omega,
                               se_omega_n=model.se_omega, inertia_factor=coin.inertia_factor,
                               psi_hint=model.psi)
    elif markers:
        warnings.append(f"Berry phase: only {len(mk)} marker frames with the face usable "
                        f"(need {cfg.berry_min_frames})")
    # agreement and the choice
    diffs: dict[str, float] = {}
    text = []
    agree = True
    if model_ok:
        d = model.psi - plane.psi
        tol = cfg.agree_z * math.hypot(model.se_psi, se_plane) + cfg.agree_tol  # shared bias
        agree = abs(d) <= tol
        diffs["model_minus_plane"] = d
        text.append(f"model - plane = {d:+.4f} rad ({'within' if agree else 'outside'} "
                    f"{tol:.4f})")
    berry_backs_model = False
    if berry is not None:
        ref_psi, ref_se = (model.psi, model.se_psi) if model_ok else (plane.psi, se_plane)
        se_b = (berry.ci95[1] - berry.ci95[0]) / (2 * Z95)
        d = berry.psi - ref_psi
        tol = cfg.agree_z * math.hypot(se_b, ref_se) + cfg.agree_tol
        diffs["berry_minus_" + ("model" if model_ok else "plane")] = d
        text.append(f"berry - {'model' if model_ok else 'plane'} = {d:+.4f} rad "
                    f"({'within' if abs(d) <= tol else 'outside'} {tol:.4f})")
        if abs(d) > tol:
            warnings.append(f"Berry-phase psi {berry.psi:.4f} disagrees with {ref_psi:.4f}")
        berry_backs_model = model_ok and abs(d) <= tol
    method = cfg.psi_method
    if method == "auto":
        method = "model" if model_ok and (agree or berry_backs_model) else "plane"
        if model_ok and not agree:
            warnings.append(f"model psi {model.psi:.4f} and plane psi {plane.psi:.4f} disagree; "
                            + ("the Berry phase agrees with the model: reporting the model fit"
                               if berry_backs_model else "reporting the plane fit"))
    if method == "model" and not model_ok:
        warnings.append("model fit unavailable: reporting the plane fit")
        method = "plane"
    if method == "berry" and berry is None:
        warnings.append("Berry phase unavailable: reporting the plane fit")
        method = "plane"
    if method == "model":
        psi, psi_ci, axis = model.psi, psi_model_ci, model.axis
    elif method == "berry":
        psi, psi_ci = berry.psi, berry.ci95
        axis = model.axis if model_ok else plane.axis
    else:
        psi, psi_ci, axis = plane.psi, plane.ci95, plane.axis
    # up direction, φ, τ
    cen = [(f.t, f.centre_uv) for f in fk if f.centre_uv is not None]
    up = up_from_track(np.array([c[0] for c in cen]),
                       np.array([c[1] for c in cen]).reshape(-1, 2),
                       min_frames=cfg.gravity_min_frames, min_z=cfg.gravity_z)
    if up.source != "track":
        warnings.append(f"up direction: image-up assumed ({up.reason})")
    phi = float(math.acos(min(max(float(up.up @ axis), -1.0), 1.0)))
    om_tau = omega if omega is not None else float("nan")
    tau = fit_tau(t, nv, up.up, om_tau) if math.isfinite(om_tau) else {}
    if tau:
        tau["A_expected"] = math.cos(psi) * math.cos(phi)
        tau["B_expected"] = math.sin(psi) * math.sin(phi)
    p = float(p_same_side(psi))
    p_ci = p_interval(psi_ci) if all(math.isfinite(v) for v in psi_ci) else (math.nan, math.nan)
    p_pp = float(p_same_side_general(psi, phi))
    raw = np.array([by_frame[int(fr)].candidates[0] for fr in sr.frames])
    return TossEstimate(
        psi=float(psi), psi_folded=float(min(psi, math.pi - psi)),
        psi_ci95=(float(psi_ci[0]), float(psi_ci[1])), psi_method=method,
        psi_plane=plane.psi, psi_plane_ci95=plane.ci95,
        psi_model=psi_model, psi_model_ci95=psi_model_ci,
        psi_berry=None if berry is None else berry.psi,
        psi_berry_ci95=None if berry is None else berry.ci95,
        omega_n=omega, omega_n_ci95=omega_ci,
        omega_n_rev_s=None if omega is None else omega / (2 * math.pi),
        omega_n_rev_s_ci95=None if omega_ci is None else (omega_ci[0] / (2 * math.pi),
                                                           omega_ci[1] / (2 * math.pi)),
        axis=tuple(float(v) for v in axis), up=tuple(float(v) for v in up.up),
        up_source=up.source, phi=phi, p=p, p_ci95=p_ci, p_psi_phi=p_pp, tau=tau,
        agreement={"text": "; ".join(text) or "single estimate", **diffs},
        frames_used=int(kept.sum()), frames_total=len(fns), sign_resolution=sr.to_dict(),
        frames=sr.frames, t=sr.t, chosen_index=sr.chosen, normals=sr.normals,
        raw_normals=raw, used=kept, warnings=tuple(warnings))


def _markers(measurements: Sequence[FrameMeasurement]) -> dict[int, tuple[float, float]]:
    return {int(m.frame): m.marker_uv for m in measurements
            if m.marker_uv is not None and m.heads_visible}

"""One toss, measurements → ψ with its interval, ω_N, φ, p: :func:`estimate_toss`.

Steps (one function each, in order): the candidates per frame
(:mod:`coinvision.normals.candidates`, or the perspective poses), the usable-frame check,
sign resolution (:mod:`coinvision.normals.signs`), the kept frames as the estimators' inputs,
every registered ψ estimator (:mod:`coinvision.estimate.registry`: the plane fit with a
bootstrap interval, the robust precession-model fit which gives ω_N, the Berry phase from
the marker where seen), their agreement, the choice of ``psi``, the up direction K from the
centre's track with φ = ∠(K, M̂) and the Theorem-1* fit of τ(t) = N·K, then p(ψ) with its
interval and p(ψ, φ).

Intervals come from each toss's own evidence: the fits' residuals (bootstrap over frames,
Gauss–Newton with the time-correlated sandwich) and the pose-misfit term
(:func:`coinvision.estimate.methods.pose_misfit`, with Student t multipliers); no constant
is tuned on renders.

Where the sign resolution found competing labellings (``SignResolution.alternatives``:
a stretch of the flight mirrored, which the motion model cannot rank below the chosen path),
the reported ``psi_ci95`` is widened by the ψ shift each would make (the sign path's
uncertainty carried into the interval; the per-method intervals are left as fitted).

Choice of ``psi`` (``psi_method = "auto"``): the model fit when it converged and agrees with
the plane fit (|Δψ| ≤ ``agree_z``·√(se_model² + se_plane²) + ``agree_tol``) or, failing that,
with the independent Berry-phase estimate (the same test); else the plane fit (with a
warning). Conventions: camera frame (``docs/conventions.md`` §1), rad, rad/s, s; ψ ∈ [0, π]
about M̂ oriented by the rotation sense (``docs/conventions.md`` §3).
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
from coinvision.estimate.methods import Z95, UpDirection, fit_tau, p_interval, up_from_track
from coinvision.estimate.registry import (
    EstimatorInputs,
    PsiEstimate,
    estimator_names,
    estimators,
)
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import FrameNormals, NormalsConfig, normals_for_toss
from coinvision.normals.perspective import perspective_normals_for_toss
from coinvision.normals.signs import SignResolution, SignsConfig, resolve_signs
from coinvision.physics.probability import p_same_side, p_same_side_general

__all__ = ["EstimateConfig", "TossEstimate", "estimate_toss"]

log = logging.getLogger(__name__)

#: The built-in choices of ``EstimateConfig.psi_method`` ("auto" and the built-in
#: estimators; a registered estimator's name is accepted too).
PSI_METHODS = ("auto", "model", "plane", "berry")


@dataclass(frozen=True)
class EstimateConfig:
    """Settings of the estimate stage (keyword-only).

    Parameters
    ----------
    psi_method : {"auto", "model", "plane", "berry"} or a registered estimator's name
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

    def __post_init__(self) -> None:
        names = ("auto", *estimator_names())
        if self.psi_method not in names:
            raise ValueError(f"EstimateConfig.psi_method must be one of {names}, "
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
    resolution), ``used``; ``warnings``; ``estimates`` every registered estimator's
    :class:`~coinvision.estimate.registry.PsiEstimate` by name.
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
    estimates: dict[str, PsiEstimate] = field(default_factory=dict, repr=False)

    def summary_fields(self) -> dict[str, Any]:
        """The summary.json fields this stage provides (JSON-able)."""
        def tup(x: Any) -> Any:
            return None if x is None else [float(v) for v in x]
        per_method: dict[str, Any] = {
            "psi_plane": self.psi_plane, "psi_plane_ci95": tup(self.psi_plane_ci95),
            "psi_model": self.psi_model, "psi_model_ci95": tup(self.psi_model_ci95),
            "psi_berry": self.psi_berry, "psi_berry_ci95": tup(self.psi_berry_ci95)}
        for name, e in self.estimates.items():  # estimators registered beyond the three
            if f"psi_{name}" not in per_method:
                per_method[f"psi_{name}"] = e.psi if e.ok else None
                per_method[f"psi_{name}_ci95"] = tup(e.ci95) if e.ok else None
        return {
            "frames_used": self.frames_used, "psi": self.psi, "psi_folded": self.psi_folded,
            "psi_ci95": tup(self.psi_ci95), "psi_method": self.psi_method, **per_method,
            "agreement": self.agreement, "omega_n_rev_s": self.omega_n_rev_s,
            "omega_n_rev_s_ci95": tup(self.omega_n_rev_s_ci95), "phi": self.phi,
            "up": tup(self.up), "up_source": self.up_source, "axis": tup(self.axis),
            "p": self.p, "p_ci95": tup(self.p_ci95), "p_psi_phi": self.p_psi_phi,
            "tau": dict(self.tau), "sign_resolution": self.sign_resolution,
            "warnings": list(self.warnings),
        }


def estimate_toss(measurements: Sequence[FrameMeasurement], meta: TossMeta | None = None, *,
                  config: EstimateConfig | None = None, signs: str = "global",
                  normals_config: NormalsConfig | None = None,
                  signs_config: SignsConfig | None = None,
                  camera: PinholeCamera | None = None,
                  perspective_config: PerspectiveConfig | None = None) -> TossEstimate:
    """ψ (by every registered estimator, with 95% intervals), ω_N, φ and p for one toss.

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
        A pinhole camera: the candidates are then the perspective poses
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
    fns = _candidates(measurements, meta, normals_config, camera, perspective_config)
    _require_usable(fns, cfg)
    sr = resolve_signs(fns, method=signs, config=signs_config)
    inputs = _kept_inputs(fns, sr, measurements, meta, cfg)
    warnings = [f"sign resolution: {u}" for u in sr.unresolved]
    results = _run_estimators(inputs, warnings)
    agreement, agree, berry_backs_model = _agreement(results, cfg, warnings)
    method = _choose(results, cfg, agree, berry_backs_model, warnings)
    chosen = results[method]
    psi, psi_ci = chosen.psi, _with_alternatives(chosen.ci95, sr, warnings)
    axis = chosen.axis if chosen.axis is not None else results["plane"].axis
    up, phi, tau = _up_phi_tau(inputs, results, psi, axis, cfg, warnings)
    return _assemble(inputs, fns, sr, results, method, psi, psi_ci, axis, up, phi, tau,
                     agreement, warnings)


def _candidates(measurements: Sequence[FrameMeasurement], meta: TossMeta,
                normals_config: NormalsConfig | None, camera: PinholeCamera | None,
                perspective_config: PerspectiveConfig | None) -> list[FrameNormals]:
    """Step 1: each frame's candidate normals (orthographic, or the camera's poses).

    Under a pinhole camera the outline's systematic error is the perspective stage's
    ``rim_floor_px``, carried through the pose's geometry, so the orthographic stage's own
    term for it (``NormalsConfig.silhouette_systematic_px``) is left out there."""
    if camera is not None:
        normals_config = (normals_config or NormalsConfig()).under_pinhole()
    fns = normals_for_toss(measurements, meta, config=normals_config)
    if camera is not None:
        fns = perspective_normals_for_toss(fns, measurements, camera, meta,
                                           config=perspective_config or PerspectiveConfig())
    return fns


def _require_usable(fns: Sequence[FrameNormals], cfg: EstimateConfig) -> None:
    """Step 2: enough frames with candidates that are not edge-on, else AnalysisError."""
    with_c = [f for f in fns if f.has_candidates]
    not_edge = [f for f in with_c if "edge_on" not in f.flags]
    if len(not_edge) < cfg.min_frames:
        why = (f"all {len(with_c)} frames with a fitted ellipse are edge-on" if with_c
               and not not_edge else
               f"only {len(not_edge)} usable frames (not edge-on) of {len(fns)}; need "
               f"{cfg.min_frames}")
        raise AnalysisError(f"too few usable frames: {why}")


def _kept_inputs(fns: list[FrameNormals], sr: SignResolution,
                 measurements: Sequence[FrameMeasurement], meta: TossMeta,
                 cfg: EstimateConfig) -> EstimatorInputs:
    """Step 3: the frames sign resolution kept, as the estimators' inputs."""
    kept = sr.kept
    if kept.sum() < cfg.min_frames:
        raise AnalysisError(f"too few frames kept after sign resolution: {int(kept.sum())} of "
                            f"{len(fns)}; need {cfg.min_frames}")
    by_frame = {f.frame: f for f in fns}
    fk = [by_frame[int(fr)] for fr in sr.frames[kept]]
    se = np.array([f.se for f in fk])
    return EstimatorInputs(
        normals=sr.normals[kept], t=sr.t[kept], se=se,
        se_tilt=np.array([f.se_tilt for f in fk]),
        se_azimuth=np.array([f.se_azimuth for f in fk]),
        weights=1.0 / np.maximum(se, 1e-6) ** 2, frames=fk, measurements=list(measurements),
        signs=sr, meta=meta, config=cfg)


def _run_estimators(inputs: EstimatorInputs, warnings: list[str]) -> dict[str, PsiEstimate]:
    """Step 4: every registered estimator, in order, each seeing the earlier ones."""
    results: dict[str, PsiEstimate] = {}
    for name, fn in estimators().items():
        res = fn(replace(inputs, earlier=dict(results)))
        warnings.extend(res.warnings)
        results[name] = res
    return results


def _agreement(results: dict[str, PsiEstimate], cfg: EstimateConfig, warnings: list[str]
               ) -> tuple[dict[str, Any], bool, bool]:
    """Step 5: how the model fit, the plane fit and the Berry phase agree.

    Two estimates agree when |Δψ| ≤ ``agree_z``·√(se₁² + se₂²) + ``agree_tol`` (the slack
    for a bias they share). Returns the summary's ``agreement``, whether model and plane
    agree, and whether the Berry phase backs the model.
    """
    plane, model, berry = results["plane"], results.get("model"), results.get("berry")
    model_ok = model is not None and model.ok
    se_plane = plane.se
    diffs: dict[str, float] = {}
    text = []
    agree = True
    if model_ok:
        d = model.psi - plane.psi
        tol = cfg.agree_z * math.hypot(model.detail.se_psi, se_plane) + cfg.agree_tol
        agree = abs(d) <= tol
        diffs["model_minus_plane"] = d
        text.append(f"model - plane = {d:+.4f} rad ({'within' if agree else 'outside'} "
                    f"{tol:.4f})")
    berry_backs_model = False
    if berry is not None and berry.ok:
        ref = "model" if model_ok else "plane"
        ref_psi, ref_se = (model.psi, model.detail.se_psi) if model_ok else (plane.psi,
                                                                              se_plane)
        d = berry.psi - ref_psi
        tol = cfg.agree_z * math.hypot(berry.se, ref_se) + cfg.agree_tol
        diffs["berry_minus_" + ref] = d
        text.append(f"berry - {ref} = {d:+.4f} rad "
                    f"({'within' if abs(d) <= tol else 'outside'} {tol:.4f})")
        if abs(d) > tol:
            warnings.append(f"Berry-phase psi {berry.psi:.4f} disagrees with {ref_psi:.4f}")
        berry_backs_model = model_ok and abs(d) <= tol
    return {"text": "; ".join(text) or "single estimate", **diffs}, agree, berry_backs_model


def _choose(results: dict[str, PsiEstimate], cfg: EstimateConfig, agree: bool,
            berry_backs_model: bool, warnings: list[str]) -> str:
    """Step 6: which estimate is reported (``psi_method``; the rule in the module docstring).

    A named estimator that is not available falls back to the plane fit, with a warning.
    """
    method = cfg.psi_method
    model = results.get("model")
    model_ok = model is not None and model.ok
    if method == "auto":
        method = "model" if model_ok and (agree or berry_backs_model) else "plane"
        if model_ok and not agree:
            warnings.append(f"model psi {model.psi:.4f} and plane psi "
                            f"{results['plane'].psi:.4f} disagree; "
                            + ("the Berry phase agrees with the model: reporting the model fit"
                               if berry_backs_model else "reporting the plane fit"))
    if method not in results:
        raise ValueError(f"no psi estimator named {method!r}; registered: {tuple(results)}")
    if not results[method].ok:
        what = {"model": "model fit", "berry": "Berry phase"}.get(method, f"{method} estimate")
        warnings.append(f"{what} unavailable: reporting the plane fit")
        method = "plane"
    return method


def _with_alternatives(ci: tuple[float, float] | None, sr: SignResolution,
                       warnings: list[str]) -> tuple[float, float] | None:
    """The reported interval widened by the competing labellings (Step 6b).

    Each of the sign resolution's ``alternatives`` (labellings the motion model cannot rank
    below the chosen one) would have moved ψ by its ``delta_psi``; the truth may lie under
    either, so the interval is the union of the chosen one and its copies shifted by each
    ``delta_psi`` (the uncertainty of the sign path carried into ψ's interval).
    """
    alts = [a for a in sr.alternatives if math.isfinite(a.delta_psi)]
    if ci is None or not alts:
        return ci
    d_lo = min(0.0, *(a.delta_psi for a in alts))
    d_hi = max(0.0, *(a.delta_psi for a in alts))
    for a in alts:
        warnings.append(f"sign resolution: another labelling ({a.frames} frames mirrored) "
                        f"fits as well and moves psi by {a.delta_psi:+.4f} rad: the interval "
                        "includes it")
    return (float(ci[0]) + d_lo, float(ci[1]) + d_hi)


def _up_phi_tau(inputs: EstimatorInputs, results: dict[str, PsiEstimate], psi: float,
                axis: np.ndarray, cfg: EstimateConfig, warnings: list[str]
                ) -> tuple[UpDirection, float, dict[str, float]]:
    """Step 7: the up direction K from the centre's track, φ = ∠(K, M̂), the τ(t) fit."""
    cen = [(f.t, f.centre_uv) for f in inputs.frames if f.centre_uv is not None]
    up = up_from_track(np.array([c[0] for c in cen]),
                       np.array([c[1] for c in cen]).reshape(-1, 2),
                       min_frames=cfg.gravity_min_frames, min_z=cfg.gravity_z)
    if up.source != "track":
        warnings.append(f"up direction: image-up assumed ({up.reason})")
    phi = float(math.acos(min(max(float(up.up @ axis), -1.0), 1.0)))
    omega = _omega(results)[0]
    om_tau = omega if omega is not None else float("nan")
    tau = fit_tau(inputs.t, inputs.normals, up.up, om_tau) if math.isfinite(om_tau) else {}
    if tau:
        tau["A_expected"] = math.cos(psi) * math.cos(phi)
        tau["B_expected"] = math.sin(psi) * math.sin(phi)
    return up, phi, tau


def _omega(results: dict[str, PsiEstimate]) -> tuple[float | None, tuple[float, float] | None]:
    """ω_N (rad/s) from the model fit (its value even unconverged) and its 95% interval."""
    model = results.get("model")
    fit = model.detail if model is not None else None
    if fit is None:
        return None, None
    ci = (fit.omega - Z95 * fit.se_omega, fit.omega + Z95 * fit.se_omega) if model.ok else None
    return fit.omega, ci


def _assemble(inputs: EstimatorInputs, fns: list[FrameNormals], sr: SignResolution,
              results: dict[str, PsiEstimate], method: str, psi: float,
              psi_ci: tuple[float, float] | None, axis: np.ndarray, up: UpDirection,
              phi: float, tau: dict[str, float], agreement: dict[str, Any],
              warnings: list[str]) -> TossEstimate:
    """Step 8: p(ψ), its interval, p(ψ, φ) and the TossEstimate."""
    psi_ci = psi_ci if psi_ci is not None else (math.nan, math.nan)
    p = float(p_same_side(psi))
    p_ci = p_interval(psi_ci) if all(math.isfinite(v) for v in psi_ci) else (math.nan, math.nan)
    p_pp = float(p_same_side_general(psi, phi))
    by_frame = {f.frame: f for f in fns}
    raw = np.array([by_frame[int(fr)].candidates[0] for fr in sr.frames])
    omega, omega_ci = _omega(results)
    plane, model, berry = results["plane"], results.get("model"), results.get("berry")
    model_psi = model.psi if model is not None and model.detail is not None else None
    two_pi = 2 * math.pi
    return TossEstimate(
        psi=float(psi), psi_folded=float(min(psi, math.pi - psi)),
        psi_ci95=(float(psi_ci[0]), float(psi_ci[1])), psi_method=method,
        psi_plane=plane.psi, psi_plane_ci95=plane.ci95,
        psi_model=model_psi, psi_model_ci95=model.ci95 if model is not None else None,
        psi_berry=berry.psi if berry is not None and berry.ok else None,
        psi_berry_ci95=berry.ci95 if berry is not None and berry.ok else None,
        omega_n=omega, omega_n_ci95=omega_ci,
        omega_n_rev_s=None if omega is None else omega / two_pi,
        omega_n_rev_s_ci95=None if omega_ci is None else (omega_ci[0] / two_pi,
                                                           omega_ci[1] / two_pi),
        axis=tuple(float(v) for v in axis), up=tuple(float(v) for v in up.up),
        up_source=up.source, phi=phi, p=p, p_ci95=p_ci, p_psi_phi=p_pp, tau=tau,
        agreement=agreement, frames_used=int(sr.kept.sum()), frames_total=len(fns),
        sign_resolution=sr.to_dict(), frames=sr.frames, t=sr.t, chosen_index=sr.chosen,
        normals=sr.normals, raw_normals=raw, used=sr.kept.copy(), warnings=tuple(warnings),
        estimates=results)

"""Sign resolution: one candidate normal per frame, chosen by continuity over time
(docs/conventions.md §2–3).

Two methods:

``paper2007``
    The paper's greedy rule (§5.2): frame by frame, the allowed candidate whose inner product
    with the previous chosen normal is closest to the running constant (the median of the
    previous ones) and whose turning angle continues the previous one (continuous curvature).
``global`` (default)
    1. ω_N from the sign-free invariants N_X² − N_Y², 2N_XN_Y, N_Z² (and N_Z where the face
       cue fixes it): a harmonic (ω, 2ω) regression periodogram; the lowest frequency that
       fits as well as the best is taken (ψ = π/2 has no ω term).
    2. Viterbi over the candidate sequence with pairwise cost ((N_k·N_{k+1} − E)/σ)², capped,
       E(Δt) = cos²ψ + sin²ψ·cos(ω_N Δt) (the continuity invariant, exact for any gap), the
       folded ψ chosen on a grid by the least total cost; disallowed candidates (face / tilt
       cues) cost ``cue_penalty``.
    3. Precession-model fit (robust, :mod:`coinvision.normals.model`) to that sequence, then
       alternately Viterbi with the unary cost of each candidate's whitened distance from the
       model (capped) plus the pairwise cost, and refit, until the choice is stable. A second
       start from the frames fully fixed by the cues alone competes; the lower robust cost wins.
       (Each assign/refit step depends on the assignment alone, so starts that meet share
       their steps, memoised.)
    4. A chosen normal on the far side of the model (N·N_model < 0: the tangent-plane
       distance cannot tell a candidate from its antipode) takes its antipode, even where the
       frame's (misread) face cue excludes it; frames whose chosen normal is farther than
       ``outlier_z`` σ (scaled by the fit's robust χ²) from the model are not kept.
    5. Competing labellings: each stretch of the chosen path between edge-on passages (a run
       of one sign of N_Z) is mirrored Z → −Z and descended as in step 3; a result whose
       robust cost is at most the chosen one's at either fit's own noise scale is reported
       in ``alternatives`` with the ψ shift it would make (the chosen path is kept: the data
       do not decide between them, and the estimate stage widens ψ's interval by the shift).
       Near ψ = π/2 with M̂ near the line of sight the coin is edge-on most of the flight and
       a mirrored stretch costs little continuity; a bias in the normals larger than their
       errors (a misjudged camera, a blurred outline) can then make the wrong one fit as well.

Symmetries (what continuity cannot see). All inner products N_j·N_k, hence every continuity
cost, are unchanged by four global maps of the whole sequence: the identity, N → −N,
the mirror Z → −Z (R_z), and −R_z = the rotation by π about the line of sight.
- N → −N: ψ → π − ψ, M̂ unchanged, p(ψ, φ) → 1 − p(ψ, φ); broken by the face cue only
  (the tilt cue fixes σ₁σ₂, which this map keeps).
- R_z (Necker reversal): ψ → π − ψ, φ → π − φ, p(ψ, φ) unchanged; broken by either cue.
- −R_z (all σ₁ flipped): ψ, ω_N, the Berry phase slope unchanged; M̂ → (−M_X, −M_Y, M_Z),
  φ → π − φ, p(ψ, φ) → 1 − p(ψ, φ). The face cue does *not* break it; only a tilt cue does
  (the inner/rim centre offset of a thick coin, or perspective). Both cues together break all
  three. ψ_folded and p(ψ) are
  invariant under all four. Locally, segments between edge-on passages (where R_z costs
  nothing) and between face-on passages (where −R_z costs nothing) can flip independently;
  the face cue and the single precession model over the whole toss tie them together.
``unresolved`` in the result names the symmetries that no cue broke, and N → −N also where
the labelling chosen overrules the face cue in at least half of the frames that carry it
(:func:`_face_contradicted`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from coinvision.jit import kernel
from coinvision.normals.candidates import FrameNormals
from coinvision.normals.minimize import minimize_bounded
from coinvision.normals.model import (
    PrecessionFit,
    fit_precession,
    flip_model,
    initial_guess,
    tangent_frames,
)

__all__ = ["FACE_OVERRULED", "FACE_UNRESOLVED", "METHODS", "AlternativePath", "SignResolution",
           "SignsConfig", "estimate_omega", "face_entries", "resolve_signs"]

log = logging.getLogger(__name__)

METHODS = ("global", "paper2007")


@dataclass(frozen=True)
class SignsConfig:
    """Settings of the sign resolution (keyword-only).

    Parameters
    ----------
    rev_s_range : (float, float)
        Search range of ω_N / 2π, rev/s.
    psi_grid : int
        Number of folded-ψ values on (0, π/2] tried by the model-free Viterbi.
    pair_cap, unary_cap : float
        Caps on the pairwise and unary costs (σ² units): robustness to outliers.
    pair_weight : float
        Weight of the pairwise term once a model is available.
    cue_penalty : float
        Cost of choosing a candidate that the face/tilt cues exclude (σ² units). Below the
        cost of a break in continuity (``pair_cap``·``pair_weight``): a candidate on the far
        side of a few frames' wrong cues (a grey rim band read as the marker) breaks
        continuity twice, so those frames cannot flip their stretch of the sequence to −N or
        its mirror, while the cues of many frames together still break the symmetries.
    outlier_z : float
        Frames with a whitened residual beyond this (×√scale²) are not kept.
    max_iter : int
        Assign/refit iterations.
    n_piece_starts : int
        The longest pieces of the model-free path (between capped pair costs) also start the
        model fit on their own, at most this many.
    n_mirror_starts : int
        Stretches of the chosen path (between edge-on passages) whose mirror image Z → −Z is
        tried as a competing labelling, at most (0: none; :func:`_mirror_alternatives`).
    omega_tolerance : float
        The model fits inside sign resolution keep ω_N within this relative tolerance of the
        model-free estimate (step 1).
    loss, f_scale : str, float
        Robust loss of the model fit (scipy ``least_squares``' names, see
        :func:`coinvision.normals.model.fit_precession`) and its scale, σ units.
    curvature_weight : float
        paper2007: weight of the turning-angle change against the inner-product deviation.
    """

    rev_s_range: tuple[float, float] = (5.0, 120.0)
    psi_grid: int = 60
    pair_cap: float = 25.0
    unary_cap: float = 25.0
    pair_weight: float = 0.5
    cue_penalty: float = 10.0
    outlier_z: float = 5.0
    max_iter: int = 8
    n_piece_starts: int = 3
    n_mirror_starts: int = 8
    omega_tolerance: float = 0.05
    loss: str = "soft_l1"
    f_scale: float = 3.0
    curvature_weight: float = 0.5


@dataclass(frozen=True)
class AlternativePath:
    """A labelling that the motion model cannot rank below the chosen one (see
    :func:`_mirror_alternatives`).

    Parameters
    ----------
    psi : float
        ψ of its precession-model fit, rad, oriented as the chosen fit's (ψ or π − ψ,
        whichever is nearer).
    delta_psi : float
        ``psi`` minus the chosen fit's ψ, rad: how far this labelling moves ψ.
    frames : int
        Frames whose chosen candidate differs from the chosen path's.
    scale2 : float
        Its fit's robust reduced χ².
    cost_margin : float
        Its robust cost minus the chosen path's, at the reference scale that favours it the
        most (σ² units, ≤ 0).
    """

    psi: float
    delta_psi: float
    frames: int
    scale2: float
    cost_margin: float

    def to_dict(self) -> dict[str, float | int]:
        """JSON-able fields."""
        return {"psi": float(self.psi), "delta_psi": float(self.delta_psi),
                "frames": int(self.frames), "scale2": float(self.scale2),
                "cost_margin": float(self.cost_margin)}


@dataclass(frozen=True)
class SignResolution:
    """The chosen candidate of every frame.

    Parameters
    ----------
    method : str
        ``"global"`` or ``"paper2007"``.
    frames : numpy.ndarray
        (n,) frame indices, time order (all frames given, with or without candidates).
    t : numpy.ndarray
        (n,) times, s.
    chosen : numpy.ndarray
        (n,) int: chosen row of each frame's candidates (SIGN_PATTERNS order), −1 if none.
    normals : numpy.ndarray
        (n, 3) the chosen heads normals, camera frame; NaN where none.
    kept : numpy.ndarray
        (n,) bool: chosen and not rejected as an outlier.
    counts : dict
        ``frames_in``, ``with_candidates``, ``kept`` (frames after each step).
    unresolved : tuple of str
        Symmetries no cue broke (see the module docstring), empty if none.
    model : PrecessionFit or None
        The global method's last model fit (None for paper2007).
    residuals : numpy.ndarray
        (n,) whitened distance of the chosen normal from the model, σ (NaN where none).
    alternatives : tuple of AlternativePath
        The global method's competing labellings (mirror Z → −Z of one stretch between
        edge-on passages, refitted), empty if none competes: the labelling, hence ψ, is
        then not decided by the data, and the estimate's interval carries their ψ.
    """

    method: str
    frames: np.ndarray
    t: np.ndarray
    chosen: np.ndarray
    normals: np.ndarray
    kept: np.ndarray
    counts: dict[str, int]
    unresolved: tuple[str, ...] = ()
    model: PrecessionFit | None = field(default=None, repr=False)
    residuals: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    alternatives: tuple[AlternativePath, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary: method, counts, unresolved, alternatives, chosen index per
        frame."""
        return {"method": self.method, "counts": dict(self.counts),
                "unresolved": list(self.unresolved),
                "alternatives": [a.to_dict() for a in self.alternatives],
                "frames": [int(f) for f in self.frames],
                "chosen": [int(c) for c in self.chosen],
                "kept": [bool(k) for k in self.kept]}


# ----------------------------------------------------------------------------- helpers

@kernel
def _viterbi(unary: np.ndarray, pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min-cost paths of a batch of Viterbi problems (compiled; one problem is G = 1).

    Parameters
    ----------
    unary : numpy.ndarray
        (G_u, m, S) float64 state costs, with G_u = G, or 1 (shared by every problem).
    pair : numpy.ndarray
        (G, m − 1, S, S) float64 transition costs, ``pair[g, k, i, j]`` from state i at step
        k to state j at step k + 1.

    Returns
    -------
    paths : numpy.ndarray
        (G, m) int64 min-cost state sequences.
    costs : numpy.ndarray
        (G,) their costs, the sums in path order (acc_i + pair, minimum over i, + unary).

    Notes
    -----
    Ties go to the lowest state index (strict ``<``, the first minimum, as ``numpy.argmin``
    on finite costs); +∞ is a cost like any other (a forbidden state). NaN costs never win
    a comparison.
    """
    g, m1, s = pair.shape[0], pair.shape[1], unary.shape[2]
    m = unary.shape[1]
    shared = unary.shape[0] == 1
    paths = np.zeros((g, m), dtype=np.int64)
    costs = np.empty(g)
    acc = np.empty(s)
    new = np.empty(s)
    back = np.zeros((max(m, 1), s), dtype=np.int64)
    for q in range(g):
        u = 0 if shared else q
        for j in range(s):
            acc[j] = unary[u, 0, j]
        for k in range(1, m1 + 1):
            for j in range(s):
                best = acc[0] + pair[q, k - 1, 0, j]
                arg = 0
                for i in range(1, s):
                    c = acc[i] + pair[q, k - 1, i, j]
                    if c < best:
                        best = c
                        arg = i
                new[j] = best + unary[u, k, j]
                back[k, j] = arg
            for j in range(s):
                acc[j] = new[j]
        j = 0
        best = acc[0]
        for i in range(1, s):
            if acc[i] < best:
                best = acc[i]
                j = i
        costs[q] = best
        paths[q, m - 1] = j
        for k in range(m - 1, 0, -1):
            j = back[k, j]
            paths[q, k - 1] = j
    return paths, costs


def _best_of_batch(unary_one: np.ndarray, pair: np.ndarray) -> tuple[int, np.ndarray]:
    """The lowest-cost member of a batch of Viterbi problems sharing the unary costs, and its
    path (the first minimum of :func:`_viterbi`'s costs).

    unary_one (m, S), pair (G, m−1, S, S) → (g, path (m,)).
    """
    paths, costs = _viterbi(np.ascontiguousarray(unary_one, dtype=np.float64)[None],
                            np.ascontiguousarray(pair, dtype=np.float64))
    g_best = int(np.argmin(costs))
    return g_best, paths[g_best]


def _candidate_dots(cands: np.ndarray) -> np.ndarray:
    """(m−1, 4, 4) inner products of each frame's candidates with the next frame's."""
    return np.einsum("kia,kja->kij", cands[:-1], cands[1:])


def _pair_costs(cands: np.ndarray, t: np.ndarray, se: np.ndarray, psi: np.ndarray,
                omega: float, cap: float, *, dots: np.ndarray | None = None) -> np.ndarray:
    """(G, m−1, 4, 4) capped ((N_k·N_{k+1} − E)/σ)² for each folded ψ in ``psi`` (G,).

    ``dots``: :func:`_candidate_dots` of ``cands`` if already computed.
    """
    if dots is None:
        dots = _candidate_dots(cands)  # (m−1, 4, 4)
    dt = np.diff(t)
    c2 = np.cos(psi)[:, None] ** 2
    expect = c2 + (1 - c2) * np.cos(omega * dt)[None, :]  # (G, m−1)
    sig = np.hypot(se[:-1], se[1:])[None, :] * np.maximum(np.sqrt(1 - expect**2), 0.05) + 1e-3
    z = dots[None] - expect[:, :, None, None]        # one (G, m−1, 4, 4) array, in place
    z *= (1.0 / sig)[:, :, None, None]
    np.square(z, out=z)
    return np.minimum(z, cap, out=z)


def _uniform_grid_trig(grid: np.ndarray, tc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of grid[g]·tc[k], (G, m), for a uniform grid, by the recurrence
    exp(i(ω₀ + gΔ)t) = exp(iω₀t)·exp(iΔt)^g (one complex product per entry instead of two
    transcendentals; relative error ≲ G·ε)."""
    g = len(grid)
    if g < 3 or not np.allclose(np.diff(grid), grid[1] - grid[0], rtol=1e-9, atol=0):
        ph = grid[:, None] * tc[None, :]
        return np.cos(ph), np.sin(ph)
    z = np.empty((g, len(tc)), dtype=complex)
    z[0] = np.exp(1j * grid[0] * tc)
    z[1:] = np.exp(1j * (grid[1] - grid[0]) * tc)
    z = np.cumprod(z, axis=0)
    return z.real, z.imag


def estimate_omega(cands: np.ndarray, t: np.ndarray, se: np.ndarray, allowed: np.ndarray, *,
                   rev_s_range: tuple[float, float] = (5.0, 120.0),
                   reject_z: float = 4.0) -> float:
    """ω_N (rad/s) from the sign-free invariants of the candidate normals.

    Parameters
    ----------
    cands : (m, 4, 3) candidates; t : (m,) s; se : (m,) rad; allowed : (m, 4) bool.
    rev_s_range : (float, float), keyword-only
        Search range of ω_N / 2π, rev/s.
    reject_z : float, keyword-only
        Second pass: frames whose weighted residual at the first estimate exceeds this many
        robust standard deviations (1.4826 × the median absolute one) are left out, and ω is
        searched again within one grid step of it. A bad ellipse fit moves the invariants by
        tens of its standard errors, and the least-squares periodogram follows it (ω off by
        a few 0.1 %, where the frames' own noise gives ~ 0.01 %).

    Returns
    -------
    float
        The lowest trial ω whose harmonic (ω, 2ω) regression of N_X² − N_Y², 2N_XN_Y, N_Z²
        (and of the cue-fixed N_Z on ω alone) leaves a residual within 5% of the least one,
        refined by a bounded 1-D minimisation; then the same without the outlying frames.
    """
    n0 = cands[:, 0]
    feats = np.column_stack([n0[:, 0]**2 - n0[:, 1]**2, 2 * n0[:, 0] * n0[:, 1], n0[:, 2]**2])
    w = 1.0 / (se**2 + 0.01**2)
    zs = np.where(allowed, cands[:, :, 2], np.nan)
    zmin, zmax = np.nanmin(zs, axis=1), np.nanmax(zs, axis=1)
    zknown = (np.sign(zmin) == np.sign(zmax)) & (np.abs(n0[:, 2]) > 0.05)
    zval = np.where(zknown, zmin, 0.0)
    tc = t - t.mean()
    span = max(float(np.ptp(t)), 1e-6)
    lo, hi = rev_s_range
    dt_min = float(np.min(np.diff(np.sort(t)))) if len(t) > 1 else 1e-3
    hi = min(hi, 0.45 / max(dt_min, 1e-9))
    step = 2 * math.pi / (10 * span)
    grid = np.arange(2 * math.pi * lo, 2 * math.pi * hi, step)
    if len(grid) < 3:
        grid = np.linspace(2 * math.pi * lo, 2 * math.pi * hi, 50)
    omega = _omega_search(grid, tc, feats, w, zknown, zval)
    per_frame = _omega_rss(np.array([omega]), tc, feats, w, zknown, zval, per_frame=True)[0]
    mad = 1.4826 * float(np.median(np.sqrt(per_frame)))
    keep = np.sqrt(per_frame) <= reject_z * mad
    if mad > 0 and 5 <= np.count_nonzero(keep) < len(t):
        local = np.linspace(omega - step, omega + step, 5)
        omega = _omega_search(local, tc, feats, w * keep, zknown & keep, zval)
    return omega


def _omega_rss(omegas: np.ndarray, tc: np.ndarray, feats: np.ndarray, w: np.ndarray,
               zknown: np.ndarray, zval: np.ndarray,
               trig: tuple[np.ndarray, np.ndarray] | None = None, *,
               per_frame: bool = False) -> np.ndarray:
    """Weighted residual of the harmonic regressions at each trial ω: (G,), or (G, m) per
    frame if ``per_frame`` (see :func:`estimate_omega`)."""
    if trig is None:
        ph = np.atleast_1d(np.asarray(omegas, float))[:, None] * tc[None, :]
        c, s = np.cos(ph), np.sin(ph)
    else:
        c, s = trig
    xt = np.stack([np.ones_like(c), c, s, (c - s) * (c + s), 2 * c * s],
                  axis=1)  # (G, 5, m): 1, cos, sin of ω t and 2ω t
    xtw = xt * w  # (G, 5, m)
    x = xt.transpose(0, 2, 1)
    coef = np.linalg.solve(xtw @ x + 1e-9 * np.eye(5), xtw @ feats)  # (G, 5, 3)
    r = feats[None] - x @ coef
    total = np.einsum("gmf,gmf,m->gm", r, r, w)
    wz, yz = w[zknown], zval[zknown]
    if np.count_nonzero(zknown) >= 6:
        x3t = xt[:, :3][:, :, zknown]
        x3tw = x3t * wz
        x3 = x3t.transpose(0, 2, 1)
        coef3 = np.linalg.solve(x3tw @ x3 + 1e-9 * np.eye(3), (x3tw @ yz)[..., None])
        r3 = yz[None] - (x3 @ coef3)[..., 0]
        total[:, zknown] += r3 * r3 * wz
    return total if per_frame else total.sum(axis=1)


def _omega_search(grid: np.ndarray, tc: np.ndarray, feats: np.ndarray, w: np.ndarray,
                  zknown: np.ndarray, zval: np.ndarray) -> float:
    """The lowest refined local minimum of :func:`_omega_rss` on ``grid`` within 5% of the
    least one (see :func:`estimate_omega`)."""
    def rss(omegas: np.ndarray, trig: tuple[np.ndarray, np.ndarray] | None = None
            ) -> np.ndarray:
        return _omega_rss(omegas, tc, feats, w, zknown, zval, trig)

    r = rss(grid, _uniform_grid_trig(grid, tc))
    best = float(r.min())
    # local minima of the grid near the best, each refined (a grid step can miss a narrow
    # minimum's depth: at ψ ≈ π/2 the true ω and 2ω fit equally well); then the lowest
    # frequency whose refined residual is within 5% of the least one
    interior = np.r_[True, r[1:-1] <= np.minimum(r[:-2], r[2:]), True]
    cand_idx = np.nonzero(interior & (r <= best * 3.0 + 1e-12))[0]
    if not len(cand_idx):
        cand_idx = np.array([int(np.argmin(r))])
    cand_idx = cand_idx[np.argsort(r[cand_idx])][:6]
    refined: list[tuple[float, float]] = []
    for i in cand_idx:
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        if b > a:
            x, fx, _ = minimize_bounded(lambda o: float(rss(np.array([o]))[0]), float(a),
                                        float(b), xatol=float(1e-4 * grid[i]))
            refined.append((x, fx))
        else:
            refined.append((float(grid[i]), float(r[i])))
    # and each one's sub-harmonic: at ψ ≈ π/2 the invariants move at 2ω alone, and the true
    # ω's minimum, whose 2ω term turns twice as fast, is four times as sharp as the one at
    # 2ω; between grid points it can read 100× its depth and fall outside the 3× above
    step = float(grid[1] - grid[0]) if len(grid) > 1 else 0.0
    for i in cand_idx:
        half = 0.5 * float(grid[i])
        if step > 0 and half - step >= float(grid[0]):
            x, fx, _ = minimize_bounded(lambda o: float(rss(np.array([o]))[0]), half - step,
                                        half + step, xatol=float(1e-4 * half))
            refined.append((x, fx))
    least = min(v for _, v in refined)
    return min(o for o, v in refined if v <= least * 1.05 + 1e-12)


def _whitened_d2(cands: np.ndarray, pred: np.ndarray, se_t: np.ndarray,
                 se_a: np.ndarray) -> np.ndarray:
    """(m, 4) squared whitened distance of each candidate from the model prediction.

    Measured in the candidate's tangent plane, so blind to N → −N (a candidate and its
    antipode are equally far): see :func:`_unmix`.
    """
    m = len(cands)
    flat = cands.reshape(-1, 3)
    e_t, e_a = tangent_frames(flat)
    r = np.repeat(pred, 4, axis=0) - flat
    zt = np.einsum("ij,ij->i", r, e_t).reshape(m, 4) / se_t[:, None]
    za = np.einsum("ij,ij->i", r, e_a).reshape(m, 4) / se_a[:, None]
    return zt * zt + za * za


def _unmix(cands: np.ndarray, idx: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Chosen candidates on the far hemisphere from the model (N·N_model < 0) → antipodes.

    Neither the model fit's residuals nor the assignment's costs can tell a candidate from its
    antipode (row 3 − i), so without a face cue a sequence can mix N and −N segments (joined
    at capped pair costs) while fitting the model as well as the unmixed one. Returns idx,
    where each such frame takes its antipode, also where its cues exclude it (the outlier
    test, blind to N → −N, then judges it as any other frame).

    Only a face cue can exclude the antipode (the tilt cue fixes σ₁σ₂, which N → −N keeps),
    and the model was fitted under every frame's face cue, so a frame on its far side is one
    whose face was misread (on textured backdrops, a heads frame whose painted disk was not
    found, read as tails): its ellipse, hence its normal up to sign, is as good as any, and
    the model outvotes its one cue. Dropping such frames lost up to ~15 % of a toss's frames.
    """
    rows = np.arange(len(idx))
    anti = np.einsum("ij,ij->i", cands[rows, idx], pred) < 0
    return np.where(anti, 3 - idx, idx)


def _fit_chosen(cands: np.ndarray, t: np.ndarray, idx: np.ndarray, se_t: np.ndarray,
                se_a: np.ndarray, cfg: SignsConfig, omega: float,
                weights: np.ndarray, sel: np.ndarray | None = None) -> PrecessionFit | None:
    nv = cands[np.arange(len(idx)), idx]
    if sel is None:
        sel = np.ones(len(idx), bool)
    if np.count_nonzero(sel) < 5:
        return None
    try:
        init = initial_guess(nv[sel], t[sel], weights=weights[sel], omega=omega)
        bounds = (omega * (1 - cfg.omega_tolerance), omega * (1 + cfg.omega_tolerance))
        return fit_precession(nv[sel], t[sel], se_tilt=se_t[sel], se_azimuth=se_a[sel],
                              init=init, loss=cfg.loss, f_scale=cfg.f_scale,
                              omega_bounds=bounds)
    except (ValueError, np.linalg.LinAlgError) as exc:
        log.debug("model fit failed: %s", exc)
        return None


def _robust_cost(d2: np.ndarray, cap: float) -> float:
    return float(np.sum(np.minimum(d2, cap)))


#: A descent from a start (assignment, selection) to a stable (assignment, fit, d²).
_Result = tuple[np.ndarray, PrecessionFit | None, np.ndarray | None]


def _mirror_alternatives(cands: np.ndarray, allowed: np.ndarray, t: np.ndarray,
                         se_t: np.ndarray, best: _Result,
                         descend: Callable[[np.ndarray, np.ndarray | None], _Result],
                         cost_at: Callable[[_Result, float], float], cfg: SignsConfig
                         ) -> tuple[AlternativePath, ...]:
    """Labellings that differ from ``best`` by the mirror Z → −Z of one stretch and that the
    motion model cannot rank below it.

    Between two edge-on passages (where N_Z changes sign) a stretch's mirror image costs
    little continuity: its normals and their mirrors (the other σ₂, rows 0 ↔ 2, 1 ↔ 3) are
    2|N_Z| apart, which near ψ = π/2 with M̂ near the line of sight is a few degrees all
    flight long. Only the precession model over the whole flight tells them apart, and where
    the normals carry a bias larger than their errors (a misjudged camera, a blurred
    outline) it may not. Each stretch of the chosen path (a run of one sign of N_Z with a
    frame whose mirror lies more than 2 ``se_tilt`` away, and no frame whose face cue fixes
    the sign of N_Z: such a frame breaks the mirror by itself) is mirrored, then descended
    (Viterbi/refit) as any start. A result competes when its robust cost is at most the
    chosen one's at either fit's own scale (the robust χ²'s of the two fits): which
    labelling wins then depends on which fit's noise level is taken as the truth's, i.e. the
    data do not decide. At most ``cfg.n_mirror_starts`` stretches are tried (those with the
    most such frames).
    """
    idx0, fit0, _ = best
    m = len(t)
    if fit0 is None or cfg.n_mirror_starts <= 0 or m < 2:
        return ()
    rows = np.arange(m)
    nz = cands[rows, idx0, 2]
    mirror = cands[rows, idx0 ^ 2]
    apart = np.arccos(np.clip(np.einsum("ij,ij->i", cands[rows, idx0], mirror), -1.0, 1.0))
    telling = apart > 2.0 * se_t
    sign = np.where(nz >= 0, 1, -1)
    edges = np.r_[0, np.nonzero(np.diff(sign))[0] + 1, m]
    runs = [(int(edges[i]), int(edges[i + 1])) for i in range(len(edges) - 1)]
    # a face cue allows one sign of N_Z only: rows (0, 1) have σ₂ = +, rows (2, 3) σ₂ = −
    face = ~(allowed[:, :2].any(axis=1) & allowed[:, 2:].any(axis=1))
    runs = [r for r in runs if telling[r[0]:r[1]].any()]
    if len(runs) < 2:  # mirroring the only stretch is the global mirror, which costs nothing
        return ()
    runs = [r for r in runs if not face[r[0]:r[1]].any()]
    runs.sort(key=lambda r: -int(telling[r[0]:r[1]].sum()))
    out: list[AlternativePath] = []
    seen = {idx0.tobytes(), (3 - idx0).tobytes()}
    for a, b in runs[:cfg.n_mirror_starts]:
        start = idx0.copy()
        start[a:b] ^= 2
        res = descend(start, None)
        idx, fit, _ = res
        if fit is None or idx.tobytes() in seen:
            continue
        seen.add(idx.tobytes())
        margin = min(cost_at(res, s) - cost_at(best, s) for s in (fit0.scale2, fit.scale2))
        if margin > 0:
            continue
        psi = fit.psi if abs(fit.psi - fit0.psi) <= abs(math.pi - fit.psi - fit0.psi) \
            else math.pi - fit.psi
        same = np.minimum(np.count_nonzero(idx != idx0), np.count_nonzero(idx != 3 - idx0))
        out.append(AlternativePath(psi=float(psi), delta_psi=float(psi - fit0.psi),
                                   frames=int(same), scale2=float(fit.scale2),
                                   cost_margin=float(margin)))
        log.debug("mirror of frames %d-%d: psi %.4f (chosen %.4f), margin %.1f", a, b - 1,
                  psi, fit0.psi, margin)
    return tuple(out)


def _global(cands: np.ndarray, allowed: np.ndarray, t: np.ndarray, se: np.ndarray,
            se_t: np.ndarray, se_a: np.ndarray, cfg: SignsConfig
            ) -> tuple[np.ndarray, PrecessionFit | None, tuple[AlternativePath, ...]]:
    m = len(t)
    penalty = np.where(allowed, 0.0, cfg.cue_penalty)
    weights = 1.0 / np.maximum(se, 1e-6) ** 2
    omega = estimate_omega(cands, t, se, allowed, rev_s_range=cfg.rev_s_range)
    psi_grid = np.linspace(math.pi / 2 / cfg.psi_grid, math.pi / 2, cfg.psi_grid)
    pair = _pair_costs(cands, t, se, psi_grid, omega, cfg.pair_cap,
                       dots=_candidate_dots(cands))
    g_best, path = _best_of_batch(penalty, pair)
    starts: list[tuple[np.ndarray, np.ndarray | None]] = [(path, None)]
    fixed = allowed.sum(axis=1) == 1
    if np.count_nonzero(fixed) >= 8:
        starts.append((np.where(fixed, np.argmax(allowed, axis=1), path), fixed))
    # the path may break (capped pair costs) at outliers, face-on and edge-on passages, where
    # a symmetric copy of the rest costs nothing: also start from its longest pieces alone
    along = pair[g_best, np.arange(m - 1), path[:-1], path[1:]]
    cut = np.nonzero(along >= 0.5 * cfg.pair_cap)[0]
    bounds = np.r_[0, cut + 1, m]
    pieces = sorted(((bounds[i], bounds[i + 1]) for i in range(len(bounds) - 1)),
                    key=lambda ab: t[ab[1] - 1] - t[ab[0]], reverse=True)
    if len(pieces) > 1:
        for a, b in pieces[:cfg.n_piece_starts]:
            if b - a >= 8:
                sel = np.zeros(m, bool)
                sel[a:b] = True
                starts.append((path, sel))
    # the greedy rule's path: a start that follows the local continuity alone, where the
    # model-free Viterbi's one ψ can join mirror-image segments (thickness-biased tilts)
    starts.append((_paper2007(cands, allowed, t, cfg), None))
    # Each step is a function of the assignment alone (fit → Viterbi → next assignment), so
    # starts whose assignments meet share their fits and steps: memoised by assignment.
    dots = _candidate_dots(cands)
    memo: dict[bytes, tuple[PrecessionFit | None, np.ndarray | None]] = {}
    nxt: dict[bytes, np.ndarray] = {}

    def fit_d2(idx: np.ndarray, sel: np.ndarray | None
               ) -> tuple[PrecessionFit | None, np.ndarray | None]:
        key = idx.tobytes() if sel is None else None
        if key is not None and key in memo:
            return memo[key]
        fit = _fit_chosen(cands, t, idx, se_t, se_a, cfg, omega, weights, sel)
        d2 = None if fit is None else _whitened_d2(cands, fit.predict(t), se_t, se_a)
        if key is not None:
            memo[key] = (fit, d2)
        return fit, d2

    def descend(idx: np.ndarray, sel: np.ndarray | None
                ) -> tuple[np.ndarray, PrecessionFit | None, np.ndarray | None]:
        """Alternate Viterbi and refit from ``idx`` until the assignment is stable."""
        fit, d2 = fit_d2(idx, sel)
        for _ in range(cfg.max_iter):
            if fit is None:
                break
            key = idx.tobytes() if sel is None else None
            if key is not None and key in nxt:
                new_idx = nxt[key]
            else:
                unary = (np.minimum(d2 / fit.scale2, cfg.unary_cap) + penalty)[None]
                pc = cfg.pair_weight * _pair_costs(cands, t, se, np.array([fit.psi]),
                                                   fit.omega, cfg.pair_cap, dots=dots)
                new_idx = _viterbi(unary, pc)[0][0]
                if key is not None:
                    nxt[key] = new_idx
            if np.array_equal(new_idx, idx) and sel is None:
                break
            idx, sel = new_idx, None
            fit, d2 = fit_d2(idx, None)
        return idx, fit, d2

    def cost_at(res: tuple[np.ndarray, PrecessionFit | None, np.ndarray | None],
                s_ref: float) -> float:
        idx, fit, d2 = res
        if fit is None or d2 is None:
            return math.inf
        return _robust_cost(d2[np.arange(m), idx] / s_ref, cfg.unary_cap) + float(
            penalty[np.arange(m), idx].sum())

    results = [descend(start, sel) for start, sel in starts]
    # the starts' results compete on one scale: each fit's own robust χ² (scale2) would make
    # a worse fit cheaper (its residuals divided by a larger scale)
    scales = [fit.scale2 for _, fit, _ in results if fit is not None]
    s_ref = min(scales) if scales else 1.0
    costs = [cost_at(r, s_ref) for r in results]
    for s_i, cost in enumerate(costs):
        log.debug("global start %d: cost %.1f", s_i, cost)
    best = results[int(np.argmin(costs))]
    alternatives = _mirror_alternatives(cands, allowed, t, se_t, best, descend, cost_at, cfg)
    return best[0], best[1], alternatives


#: How an entry of a sign resolution's ``unresolved`` on heads and tails (N → −N) starts,
#: and how it starts where the labelling chosen overrules the face cue
#: (:func:`_face_contradicted`) rather than there being none.
FACE_UNRESOLVED = "face:"
FACE_OVERRULED = "face: the labelling chosen contradicts the face cue"


def face_entries(unresolved: Sequence[object]) -> list[str]:
    """The entries of a sign resolution's ``unresolved`` that leave heads and tails open
    (they start with :data:`FACE_UNRESOLVED`)."""
    return [str(u) for u in unresolved if str(u).startswith(FACE_UNRESOLVED)]


def _face_contradicted(fns: Sequence[FrameNormals], vi: np.ndarray, normals: np.ndarray
                       ) -> tuple[int, int]:
    """(frames whose chosen normal ``normals`` (k, 3) has N_Z against their face cue, frames
    with a face cue) among the frames ``vi``: the face cue is the only one that breaks
    N → −N, so where at least half of its frames are overruled (by continuity with the rest
    and their tilt cues) it no longer decides the labelling."""
    sign = np.array([fns[i].face_sign for i in vi], dtype=float)
    nz = normals[:, 2] * sign
    cued = (sign != 0) & (np.abs(normals[:, 2]) > 1e-9)
    return int(np.count_nonzero(cued & (nz < 0))), int(np.count_nonzero(cued))


def _paper2007(cands: np.ndarray, allowed: np.ndarray, t: np.ndarray,
               cfg: SignsConfig) -> np.ndarray:
    """The paper's greedy rule (module docstring): the chosen row of each frame, (m,)."""
    cands = np.ascontiguousarray(cands, dtype=np.float64)
    m, s = cands.shape[0], cands.shape[1]
    # the kernel's arrays made here: a kernel that allocates none compiles faster
    idx = np.zeros(m, dtype=np.int64)
    options = np.zeros(s, dtype=np.int64)
    work = np.zeros((3, s))
    sorted_dots = np.zeros(max(m - 1, 1))
    _greedy_path(cands, np.ascontiguousarray(allowed, dtype=np.bool_),
                 float(cfg.curvature_weight), idx, options, work, sorted_dots)
    return idx


@kernel
def _greedy_path(cands: np.ndarray, allowed: np.ndarray, curvature_weight: float,
                 idx: np.ndarray, options: np.ndarray, work: np.ndarray,
                 sorted_dots: np.ndarray) -> None:
    """The greedy rule's path (compiled): cands (m, 4, 3), allowed (m, 4) → rows ``idx``
    (m,) int64, written in place.

    Frame by frame, among the allowed candidates (all four if none is), the one whose inner
    product with the previous choice is closest to the median of the previous inner products,
    plus ``curvature_weight``·|Δ turning angle|/π from the third choice on (the first choice
    after frame 0 maximises the inner product). Ties go to the lowest row.

    The caller passes the work arrays (none is allocated here, which makes the kernel
    quicker to compile): ``idx`` (m,) int64 zeros, ``options`` (4,) int64, ``work`` (3, 4)
    float64 (per option: the inner product, the cost, the turning angle) and
    ``sorted_dots`` (max(m − 1, 1),) float64.
    """
    m, s = cands.shape[0], cands.shape[1]
    for i in range(s):
        if allowed[0, i]:
            idx[0] = i
            break
    n_dots = 0
    prev_turn = 0.0
    have_turn = False
    for k in range(1, m):
        r = idx[k - 1]
        p0, p1, p2 = cands[k - 1, r, 0], cands[k - 1, r, 1], cands[k - 1, r, 2]
        n_opt = 0
        for i in range(s):
            if allowed[k, i]:
                options[n_opt] = i
                n_opt += 1
        if n_opt == 0:
            for i in range(s):
                options[i] = i
            n_opt = s
        for q in range(n_opt):
            o = options[q]
            work[0, q] = cands[k, o, 0] * p0 + cands[k, o, 1] * p1 + cands[k, o, 2] * p2
        if n_dots == 0:
            best = 0
            for q in range(1, n_opt):
                if work[0, q] > work[0, best]:
                    best = q
            j = options[best]
        else:
            h = n_dots // 2
            if n_dots % 2 == 1:
                const = sorted_dots[h]
            else:
                const = (sorted_dots[h - 1] + sorted_dots[h]) / 2.0
            for q in range(n_opt):
                work[1, q] = abs(work[0, q] - const)
                work[2, q] = 0.0
            if k >= 2:
                rr = idx[k - 2]
                a0 = p0 - cands[k - 2, rr, 0]
                a1 = p1 - cands[k - 2, rr, 1]
                a2 = p2 - cands[k - 2, rr, 2]
                dp = a0 * p0 + a1 * p1 + a2 * p2
                a0, a1, a2 = a0 - dp * p0, a1 - dp * p1, a2 - dp * p2
                for q in range(n_opt):
                    o = options[q]
                    b0, b1, b2 = cands[k, o, 0] - p0, cands[k, o, 1] - p1, cands[k, o, 2] - p2
                    dp = b0 * p0 + b1 * p1 + b2 * p2
                    b0, b1, b2 = b0 - dp * p0, b1 - dp * p1, b2 - dp * p2
                    x0, x1, x2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
                    work[2, q] = math.atan2(x0 * p0 + x1 * p1 + x2 * p2,
                                            a0 * b0 + a1 * b1 + a2 * b2)
                if have_turn:
                    for q in range(n_opt):
                        work[1, q] = work[1, q] + curvature_weight * abs(
                            work[2, q] - prev_turn) / math.pi
            best = 0
            for q in range(1, n_opt):
                if work[1, q] < work[1, best]:
                    best = q
            j = options[best]
            if k >= 2:
                prev_turn = work[2, best]
                have_turn = True
        dot = cands[k, j, 0] * p0 + cands[k, j, 1] * p1 + cands[k, j, 2] * p2
        pos = n_dots                       # insert into the sorted inner products
        while pos > 0 and sorted_dots[pos - 1] > dot:
            sorted_dots[pos] = sorted_dots[pos - 1]
            pos -= 1
        sorted_dots[pos] = dot
        n_dots += 1
        idx[k] = j


def resolve_signs(frame_normals: Sequence[FrameNormals], *, method: str = "global",
                  config: SignsConfig | None = None) -> SignResolution:
    """Choose one candidate normal per frame by continuity (module docstring).

    Parameters
    ----------
    frame_normals : sequence of FrameNormals
        From :func:`coinvision.normals.candidates.normals_for_toss` (any order).
    method : {"global", "paper2007"}, keyword-only
    config : SignsConfig, optional, keyword-only

    Returns
    -------
    SignResolution
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    cfg = config or SignsConfig()
    fns = sorted(frame_normals, key=lambda f: (f.t, f.frame))
    n = len(fns)
    frames = np.array([f.frame for f in fns], dtype=np.int64)
    t_all = np.array([f.t for f in fns], dtype=float)
    valid = np.array([f.has_candidates for f in fns], dtype=bool)
    chosen = np.full(n, -1, dtype=np.int64)
    normals = np.full((n, 3), np.nan)
    kept = np.zeros(n, dtype=bool)
    resid = np.full(n, np.nan)
    vi = np.nonzero(valid)[0]
    counts = {"frames_in": n, "with_candidates": len(vi), "kept": 0}
    model = None
    alternatives: tuple[AlternativePath, ...] = ()
    against = carried = 0   # frames whose face cue the chosen labelling overrules, with one
    if len(vi) >= 3:
        cands = np.stack([fns[i].candidates for i in vi])
        allowed = np.stack([fns[i].allowed for i in vi])
        t = t_all[vi]
        se = np.array([fns[i].se for i in vi])
        se_t = np.array([fns[i].se_tilt for i in vi])
        se_a = np.array([fns[i].se_azimuth for i in vi])
        if method == "paper2007":
            idx = _paper2007(cands, allowed, t, cfg)
            ok = np.ones(len(vi), bool)
        else:
            idx, model, alternatives = _global(cands, allowed, t, se, se_t, se_a, cfg)
            if model is not None:
                pred = model.predict(t)
                idx = _unmix(cands, idx, pred)
                d2 = _whitened_d2(cands, pred, se_t, se_a)[np.arange(len(vi)), idx]
                r = np.sqrt(d2)
                resid[vi] = r
                ok = r <= cfg.outlier_z * math.sqrt(model.scale2)
            else:
                ok = np.ones(len(vi), bool)
        face_any = any("face_cue" in fns[i].flags for i in vi)
        disk = np.array([fns[i].disk_seen is True for i in vi])
        if not face_any and disk.any():
            # no face cue: orient the whole sequence so that the painted face seen is heads
            # (one face painted, always the same one in view); an assumption, still reported
            nz = cands[np.arange(len(vi)), idx, 2][disk]
            nz = nz[np.abs(nz) > 0.05]
            if len(nz) and np.mean(nz < 0) > 0.9:
                idx = 3 - idx  # (σ₁, σ₂) → (−σ₁, −σ₂): N → −N, the tilt cue's σ₁σ₂ kept
                if model is not None:
                    model = flip_model(model)
                alternatives = tuple(replace(a, psi=math.pi - a.psi, delta_psi=-a.delta_psi)
                                     for a in alternatives)
        chosen[vi] = idx
        normals[vi] = cands[np.arange(len(vi)), idx]
        kept[vi] = ok
        against, carried = _face_contradicted(fns, vi, normals[vi])
    counts["kept"] = int(kept.sum())
    face = any("face_cue" in f.flags for f in fns if f.has_candidates)
    tilt = any("tilt_cue" in f.flags for f in fns if f.has_candidates)
    unresolved = []
    if face and 2 * against >= carried > 0:
        unresolved.append(f"{FACE_OVERRULED} in {against} of the {carried} frames that carry "
                          "it (their cue lost to the other frames' continuity and tilt cues): "
                          "the heads/tails labelling may be swapped "
                          "(N -> -N: psi -> pi - psi, p(psi, phi) -> 1 - p(psi, phi))")
    if not face:  # the tilt cue fixes σ₁σ₂, which N → −N keeps
        unresolved.append(f"{FACE_UNRESOLVED} no face cue (the painted face seen was taken as "
                          "heads): the heads/tails labelling may be swapped "
                          "(N -> -N: psi -> pi - psi, p(psi, phi) -> 1 - p(psi, phi))")
    if not face and not tilt:
        unresolved.append("mirror: no cue breaks the mirror Z -> -Z (psi -> pi - psi, "
                          "phi -> pi - phi, p(psi, phi) unchanged)")
    if not tilt:
        unresolved.append("tilt: no tilt cue: M may be rotated by pi about the line of sight "
                          "(phi -> pi - phi, p(psi, phi) -> 1 - p(psi, phi))")
    return SignResolution(method=method, frames=frames, t=t_all, chosen=chosen,
                          normals=normals, kept=kept, counts=counts,
                          unresolved=tuple(unresolved), model=model, residuals=resid,
                          alternatives=alternatives)

"""Synthetic FrameMeasurements of a torque-free coin, for the normals/signs/estimate tests.

``make_toss`` builds the truth from the precession model (physics.precession, docs/conventions.md
§3), the
body rotation Γ(t) = Rot(M̂, ω_N t)·Γ₀·Rot(e₃, −ω_pr t) for the marker, a parabolic centre
track, and projects it orthographically (docs/conventions.md §1) to ellipses with ``project_disk``:
the
rim with the thickness inflation (b/a = cos β + (h/2ρ)·sin β, axes swapped where that exceeds
1), the inner disk h/2 above the mid-plane. Noise on the ellipse parameters as stated in its
covariance (honest errors). The tests in this file check the helper itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coinvision.geometry.disk_normals import project_disk
from coinvision.geometry.ellipse import Ellipse, EllipseFit
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.types import FrameMeasurement
from coinvision.physics.precession import precession_normals
from coinvision.physics.probability import p_same_side, p_same_side_general

G_MM_S2 = 9810.0


def rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix about unit ``axis`` by ``angle`` (counter-clockwise)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@dataclass
class Truth:
    psi: float
    omega_n: float
    axis: np.ndarray
    phase: float
    up: np.ndarray
    phi: float
    p: float
    p_psi_phi: float
    normals: dict[int, np.ndarray]
    outliers: set[int]
    meta: TossMeta


def _fit(e: Ellipse, se_ctr: float, se_a: float, se_b: float, se_t: float,
         rng: np.random.Generator, noise: bool = True) -> EllipseFit:
    cov = np.diag([se_ctr**2, se_ctr**2, se_a**2, se_b**2, se_t**2])
    if noise:
        d = rng.normal(size=5) * np.sqrt(np.diag(cov))
    else:
        d = np.zeros(5)
    a, b = e.a + d[2], abs(e.b + d[3])
    th = e.theta + d[4]
    if b > a:
        a, b, th = b, a, th + math.pi / 2
    b = max(b, 1e-3 * a)
    return EllipseFit(Ellipse(e.cx + d[0], e.cy + d[1], a, b, th % math.pi), rms=0.3,
                      cov=cov, n_points=200, method="synthetic")


def make_toss(rng: np.random.Generator, *, psi: float | None = None,
              omega_rev_s: float | None = None, n_frames: int | None = None,
              fps: float | None = None, marker: bool = True, noise: bool = True,
              se_ratio: float | None = None, se_theta_deg: float | None = None,
              gaps: bool = True, n_outliers: int = 2, radius_px: float | None = None,
              axis: np.ndarray | None = None, roll: float | None = None,
              meta: TossMeta | None = None) -> tuple[list[FrameMeasurement], Truth]:
    """One synthetic toss: its measurements (time-ordered) and the truth."""
    meta = meta or TossMeta()
    coin = meta.coin
    psi = float(rng.uniform(0.5, 1.57)) if psi is None else psi
    f = float(rng.uniform(32, 44)) if omega_rev_s is None else omega_rev_s
    fps = float(rng.uniform(400, 1000)) if fps is None else fps
    n = int(rng.integers(60, 151)) if n_frames is None else n_frames
    meta = TossMeta(fps=fps, coin_diameter_mm=meta.coin_diameter_mm,
                    coin_thickness_mm=meta.coin_thickness_mm, coin_mass_g=meta.coin_mass_g,
                    inner_disk_ratio=meta.inner_disk_ratio)
    se_c = float(rng.uniform(0.001, 0.003)) if se_ratio is None else se_ratio
    se_t0 = math.radians(float(rng.uniform(0.1, 0.3)) if se_theta_deg is None else se_theta_deg)
    rad = float(rng.uniform(40, 70)) if radius_px is None else radius_px
    s = rad / coin.radius_mm
    h, rho = coin.thickness_mm, coin.radius_mm
    omega = 2 * math.pi * f
    m_hat = random_unit(rng) if axis is None else np.asarray(axis, float) / np.linalg.norm(axis)
    phase = float(rng.uniform(0, 2 * math.pi))
    roll = float(rng.uniform(-0.3, 0.3)) if roll is None else roll
    up = np.array([math.sin(roll), math.cos(roll), 0.0])
    omega_pr = coin.inertia_factor * math.cos(psi) * omega
    frames = np.arange(n) + int(rng.integers(0, 50))
    keep = np.ones(n, bool)
    if gaps:
        keep &= rng.random(n) > 0.07
        g0 = int(rng.integers(5, n - 10))
        keep[g0:g0 + int(rng.integers(2, 6))] = False
    frames = frames[keep]
    t = frames / fps
    normals = precession_normals(t, axis=m_hat, psi=psi, omega_n=omega, phase=phase)
    n0 = precession_normals(0.0, axis=m_hat, psi=psi, omega_n=omega, phase=phase)[0]
    x0 = np.cross(n0, random_unit(rng))
    x0 /= np.linalg.norm(x0)
    gamma0 = np.column_stack([x0, np.cross(n0, x0), n0])
    alpha_m, r_m = float(rng.uniform(0, 2 * math.pi)), 0.7 * rho
    body_marker = np.array([r_m * math.cos(alpha_m), r_m * math.sin(alpha_m), h / 2])
    vel = np.array([rng.uniform(-80, 80), rng.uniform(-100, 100), 0.0])  # mm/s
    t_mid = t.mean()
    out_idx = (set(rng.choice(len(t), size=n_outliers, replace=False).tolist())
               if n_outliers else set())
    u0, v0 = 160.0, 120.0
    meas = []
    truth_normals = {}
    outliers = set()
    for i, (fr, tk, nk) in enumerate(zip(frames, t, normals)):
        tc = tk - t_mid
        x = vel * tc - 0.5 * G_MM_S2 * up * tc * tc
        cu, cv = u0 + s * x[0], v0 - s * x[1]
        c = abs(nk[2])
        beta = math.acos(min(c, 1.0))
        e = project_disk(nk, rad, (cu, cv))
        c_rim = math.cos(beta) + (h / (2 * rho)) * math.sin(beta)
        fac = float(np.clip(0.3 / max(1 - c, 1e-6), 0.5, 30.0))
        se_th = min(se_t0 * fac, 0.5)
        rim_e = Ellipse(cu, cv, rad, rad * c_rim, e.theta)
        rim = _fit(rim_e, 0.05, 0.05, rad * se_c, se_th, rng, noise)
        if i in out_idx:  # an undetected bad fit
            ee = rim.ellipse
            rim = EllipseFit(Ellipse(ee.cx, ee.cy, ee.a, ee.b * float(rng.uniform(0.6, 0.8)),
                                     (ee.theta + math.radians(25)) % math.pi),
                             rms=0.3, cov=rim.cov, n_points=200, method="synthetic")
            outliers.add(int(fr))
        inner = None
        heads = None
        muv = None
        flags = set()
        if nk[2] > 0.12:
            ri = rad * meta.inner_disk_ratio
            off = 0.5 * h * s * np.array([nk[0], -nk[1]])
            ie = project_disk(nk, ri, (cu + off[0], cv + off[1]))
            inner = _fit(ie, 0.08, 0.08, ri * se_c * 2, min(se_th * 2, 0.5), rng, noise)
            if i in out_idx:
                inner = None
            heads = True
            if marker:
                d = (rot(m_hat, omega * tk) @ gamma0 @ rot(np.array([0, 0, 1.0]),
                                                           -omega_pr * tk)) @ body_marker
                muv = (cu + s * d[0] + (rng.normal() * 0.15 if noise else 0.0),
                       cv - s * d[1] + (rng.normal() * 0.15 if noise else 0.0))
        elif nk[2] < -0.3:
            heads = False
        if inner is None:
            flags.add("inner_missing")
        meas.append(FrameMeasurement(frame=int(fr), t=float(tk), rim=rim, inner=inner,
                                     marker_uv=muv, heads_visible=heads,
                                     flags=frozenset(flags)))
        truth_normals[int(fr)] = nk
    phi = float(np.arccos(np.clip(up @ m_hat, -1, 1)))
    truth = Truth(psi=psi, omega_n=omega, axis=m_hat, phase=phase, up=up, phi=phi,
                  p=float(p_same_side(psi)), p_psi_phi=float(p_same_side_general(psi, phi)),
                  normals=truth_normals, outliers=outliers, meta=meta)
    return meas, truth


def test_helper_inner_ellipse_gives_true_normal(rng):
    """Noise-free: one of the inner disk's four candidates is the true normal."""
    from coinvision.geometry.disk_normals import candidates_from_ellipse

    meas, truth = make_toss(rng, noise=False, gaps=False, n_outliers=0)
    n_checked = 0
    for m in meas:
        if m.inner is None:
            continue
        cands = candidates_from_ellipse(m.inner.ellipse).normals
        err = np.min(np.linalg.norm(cands - truth.normals[m.frame], axis=1))
        assert err < 1e-9
        n_checked += 1
    assert n_checked > 10


def test_helper_marker_lies_on_heads_face(rng):
    """The marker image is at ≤ r_m + (h/2) from the coin centre's image (in mm)."""
    meas, truth = make_toss(rng, noise=False, gaps=False, n_outliers=0, radius_px=50.0)
    s = 50.0 / truth.meta.coin.radius_mm
    r_max = math.hypot(0.7 * truth.meta.coin.radius_mm, truth.meta.coin.thickness_mm / 2)
    seen = [m for m in meas if m.marker_uv is not None]
    assert seen
    for m in seen:
        d = np.hypot(m.marker_uv[0] - m.rim.ellipse.cx, m.marker_uv[1] - m.rim.ellipse.cy) / s
        assert d <= r_max + 1e-9

"""A synthetic ReportData for the report's figure and HTML tests, and checks of its construction.

The toss follows the precession model (docs/conventions.md §3, Theorem 1*): N(t) = cos ψ·M̂ + sin
ψ·(cos(ω t +
θ₀)·Ĝ₁ + sin(ω t + θ₀)·Ĝ₂). Images are rasterised directly from the 3-D disk (each pixel is
back-projected onto the coin's plane, orthographically), independently of the ellipse formula used
for the frames table, and the test below checks the two agree.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from coinvision.physics.probability import p_same_side, p_same_side_general
from coinvision.report.data import ReportData

W, H = 160, 128
R_PX = 22.0
INNER_RATIO = 0.5
BACKGROUND, RIM_GREY, INNER_GREY = 150, 40, 235
H_OVER_R = 2.15 / 15.3  # US half dollar thickness / radius


def model_normals(t: np.ndarray, *, psi: float, omega: float, axis: np.ndarray,
                  theta0: float = 0.3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N(t) of Theorem 1* and the right-handed (Ĝ₁, Ĝ₂) used."""
    m = np.asarray(axis, float) / np.linalg.norm(axis)
    g1 = np.cross(m, [1.0, 0.0, 0.0])
    g1 /= np.linalg.norm(g1)
    g2 = np.cross(m, g1)
    ph = (omega * t + theta0)[:, None]
    n = math.cos(psi) * m + math.sin(psi) * (np.cos(ph) * g1 + np.sin(ph) * g2)
    return n, g1, g2


def raster_disk(cx: float, cy: float, normal: np.ndarray, *, radius: float = R_PX,
                inner_ratio: float = INNER_RATIO, shape: tuple[int, int] = (H, W),
                supersample: int = 3) -> np.ndarray:
    """8-bit image of a thin disk of unit normal ``normal`` centred at (cx, cy), orthographic.

    Each (sub)pixel (u, v) is back-projected to X = u − cx, Y = −(v − cy) (docs/conventions.md §1)
    and lifted
    onto the disk's plane N·P = 0; it is on the coin if |P| ≤ radius. The painted inner disk
    (|P| ≤ inner_ratio·radius) shows only if the heads face looks at the camera (N_Z > 0).
    """
    h, w = shape
    ss = supersample
    off = (np.arange(ss) + 0.5) / ss - 0.5
    uu = (np.arange(w)[:, None] + off[None, :]).reshape(-1)
    vv = (np.arange(h)[:, None] + off[None, :]).reshape(-1)
    U, V = np.meshgrid(uu, vv)
    X, Y = U - cx, -(V - cy)
    nx, ny, nz = (float(c) for c in normal)
    nz_safe = nz if abs(nz) > 1e-9 else math.copysign(1e-9, nz if nz else 1.0)
    Z = -(nx * X + ny * Y) / nz_safe
    r2 = X * X + Y * Y + Z * Z
    img = np.full(U.shape, float(BACKGROUND))
    img[r2 <= radius**2] = RIM_GREY
    if nz > 0:
        img[r2 <= (inner_ratio * radius) ** 2] = INNER_GREY
    img = img.reshape(h, ss, w, ss).mean(axis=(1, 3))
    return np.round(img).astype(np.uint8)


def ellipse_of(normal: np.ndarray, radius: float) -> tuple[float, float, float]:
    """(a, b, θ) of a disk's orthographic image: minor axis along the image of N, (n_X, −n_Y)."""
    nx, ny, nz = normal
    a, b = radius, radius * abs(nz)
    theta = (math.atan2(-ny, nx) + math.pi / 2) % math.pi
    return a, max(b, 1e-6), theta


def make_report_data(*, n_frames: int = 90, fps: float = 600.0, psi: float = 1.2,
                     rev_s: float = 38.0, axis: tuple[float, float, float] = (0.3, 0.8, 0.52),
                     seed: int = 7, with_images: bool = True,
                     noise_px: float = 0.05) -> ReportData:
    """A complete synthetic ReportData of a precessing coin flying on a parabola.

    The frames table's ellipses carry Gaussian measurement noise of ``noise_px`` (seeded).
    """
    rng = np.random.default_rng(seed)
    fr = np.arange(n_frames)
    t = fr / fps
    omega = 2 * np.pi * rev_s
    m = np.asarray(axis, float) / np.linalg.norm(axis)
    n, g1, g2 = model_normals(t, psi=psi, omega=omega, axis=m)
    cx = 30.0 + 100.0 * t / max(t[-1], 1e-9)
    cy = 95.0 - 700.0 * t + 4500.0 * t**2
    up = np.array([0.0, 1.0, 0.0])
    rows = []
    for k in range(n_frames):
        a, b, th = ellipse_of(n[k], R_PX)
        nz = n[k, 2]
        flags = []
        if abs(nz) < 0.1:
            flags.append("edge_on")
        if abs(nz) > 0.98:
            flags.append("face_on")
        heads = nz > 0 and "edge_on" not in flags
        if not heads:
            flags.append("inner_missing")
        used = "edge_on" not in flags
        rows.append({
            "frame": int(fr[k]), "t": float(t[k]), "used": used, "flags": ";".join(flags),
            "rim_cx": cx[k], "rim_cy": cy[k], "rim_a": a, "rim_b": b, "rim_theta": th,
            # the painted face sits h/2 above the mid-plane: its centre's image is offset
            # by (h/2)·(n_X, −n_Y) (orthographic, docs/conventions.md §1)
            "inner_cx": cx[k] + 0.5 * H_OVER_R * a * n[k, 0] if heads else np.nan,
            "inner_cy": cy[k] - 0.5 * H_OVER_R * a * n[k, 1] if heads else np.nan,
            "inner_a": INNER_RATIO * a if heads else np.nan,
            "inner_b": INNER_RATIO * b if heads else np.nan,
            "inner_theta": th if heads else np.nan,
            "nx": n[k, 0] if used else np.nan, "ny": n[k, 1] if used else np.nan,
            "nz": n[k, 2] if used else np.nan,
        })
    frames = pd.DataFrame(rows)
    for c in ("rim_cx", "rim_cy", "rim_a", "inner_cx", "inner_cy", "inner_a"):
        frames[c] += rng.normal(0.0, noise_px, n_frames)
    used = frames["used"].to_numpy()
    normals = n[used]
    sig1 = rng.choice([-1.0, 1.0], size=len(normals))
    sig2 = rng.choice([-1.0, 1.0], size=len(normals))
    raw = normals * np.column_stack([sig1, sig1, sig2])
    # tau = N·K = A + B cos(omega t + phase), closed form from the construction.
    gk1, gk2 = float(g1 @ up), float(g2 @ up)
    A = math.cos(psi) * float(m @ up)
    B = math.sin(psi) * math.hypot(gk1, gk2)
    phase = 0.3 - math.atan2(gk2, gk1)
    phi = math.acos(float(m @ up))
    summary = {
        "toss": "synthetic<toss>&1", "source": "/tmp/synthetic", "frames_total": n_frames,
        "frames_used": int(used.sum()), "fps": fps, "psi": psi,
        "psi_folded": min(psi, math.pi - psi), "psi_ci95": [psi - 0.004, psi + 0.005],
        "psi_method": "model", "psi_plane": psi + 0.001, "psi_model": psi,
        "psi_berry": None, "omega_n_rev_s": rev_s, "phi": phi, "p": float(p_same_side(psi)),
        "p_ci95": sorted(float(p_same_side(x)) for x in (psi - 0.004, psi + 0.005)),
        "p_psi_phi": float(p_same_side_general(psi, phi)),
        "calibration": {"ok": True, "model": "orthographic",
                        "verdict": "orthographic OK: centre offset median 0.07 px, radius ratio "
                                   "0.500 ± 0.002, rim major axis 22.0 ± 0.1 px",
                        "figures": {"centre_offset_median_px": 0.07, "radius_ratio_mean": 0.5,
                                    "radius_ratio_sd": 0.002, "inner_disk_ratio": INNER_RATIO,
                                    "rim_major_mean_px": 22.0, "focal_length_px": math.inf},
                        "warnings": []},
        "sign_resolution": {"method": "viterbi", "frames_kept": int(used.sum())},
        "warnings": ["3 edge-on frames <dropped>"], "pipeline": "default", "version": "0.1.0",
    }

    def get_image(k: int) -> np.ndarray | None:
        if not 0 <= k < n_frames:
            return None
        return raster_disk(cx[k], cy[k], n[k])

    return ReportData(summary=summary, frames=frames, t=t[used], raw_normals=raw,
                      normals=normals, axis=m, psi=psi, up=up,
                      tau_params={"A": A, "B": B, "omega": omega, "phase": phase},
                      get_image=get_image if with_images else None,
                      extra={"coin_thickness_ratio": H_OVER_R})


# --- checks of the construction itself -----------------------------------------------------------


def test_tau_closed_form_matches_normals() -> None:
    d = make_report_data(n_frames=60)
    tp = d.tau_params
    tau = d.normals @ d.up
    fit = tp["A"] + tp["B"] * np.cos(tp["omega"] * d.t + tp["phase"])
    np.testing.assert_allclose(fit, tau, atol=1e-12)


def test_frames_ellipses_match_rasterised_disk() -> None:
    """The frames table's ellipse lies on the edge of the independently rasterised coin."""
    d = make_report_data(n_frames=40)
    for _, row in d.frames.iloc[::7].iterrows():
        if row["rim_b"] < 8:
            continue
        img = d.get_image(int(row["frame"])).astype(float)
        s = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        ct, st = math.cos(row["rim_theta"]), math.sin(row["rim_theta"])
        for scale, expect_coin in ((0.75, True), (1.25, False)):
            x, y = scale * row["rim_a"] * np.cos(s), scale * row["rim_b"] * np.sin(s)
            u = row["rim_cx"] + ct * x - st * y
            v = row["rim_cy"] + st * x + ct * y
            vals = img[np.round(v).astype(int), np.round(u).astype(int)]
            if expect_coin:
                assert np.all(vals < (BACKGROUND + RIM_GREY) / 2)
            else:
                assert np.all(vals == BACKGROUND)

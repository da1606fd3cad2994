"""Benchmark of coinvision.camera: accuracy and speed, measured in one run.

Synthetic tosses (no images): a pinhole camera (f uniform in 900–1800 px, principal point at
the centre of a 640×480 image), a coin of radius 15.3 mm with an inner disk of ratio 0.5 at a
distance giving 60–120 px across (clipped to 250–600 mm), crossing the field on a parabola
while its normal precesses (ψ uniform in 0.9–1.5 rad). The exact conics are perturbed like
fitted ellipses: centre and a by σ = 0.05 px, b/a by 0.001, θ by 0.05/a rad.

Prints: the focal-length error (relative, median and max over the tosses) and the calibration
of its standard error; the per-frame normal error of the concentric-pair pose with the
estimated f and with the true f; the orthographic bias; the share of frames whose tilt is
fixed in one frame (|z| ≥ 3) and the error rate among those; the decision on orthographic
tosses; the time per frame of each function.

    python benchmarks/bench_perspective.py [--tosses 16] [--frames 60] [--seed 1]

With ``--decide TOSS_DIR [TOSS_DIR ...]`` it instead measures each toss once (the default
pipeline's measure stage) and prints the time of the camera decision
(:func:`coinvision.camera.decide.decide_camera`: concentric pairs, focal length, bias),
best of ``--repeat`` runs, with the decision itself:

    python benchmarks/bench_perspective.py --decide data/toss27 [--repeat 5]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from coinvision.camera.bias import orthographic_bias_deg
from coinvision.camera.focal import estimate_focal_length
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import concentric_pose, resolve_tilt
from coinvision.geometry.disk_normals import normal_candidates_array, project_disk
from coinvision.geometry.ellipse import Ellipse

RADIUS = 15.3
RATIO = 0.5


def perturb(e: Ellipse, rng: np.random.Generator) -> Ellipse:
    r = e.b / e.a + rng.normal(0, 0.001)
    a = e.a + rng.normal(0, 0.05)
    return Ellipse(e.cx + rng.normal(0, 0.05), e.cy + rng.normal(0, 0.05), a, r * a,
                   e.theta + rng.normal(0, 0.05 / e.a))


def toss(rng: np.random.Generator, n_frames: int, *, orthographic: bool = False):
    f = rng.uniform(900, 1800)
    diam = rng.uniform(60, 120)
    dist = float(np.clip(f * 2 * RADIUS / diam, 250, 600))
    cam = PinholeCamera.centred(f, 640, 480)
    psi = rng.uniform(0.9, 1.5)
    m = rng.normal(size=3)
    m /= np.linalg.norm(m)
    g1 = np.cross(m, [0.3, 0.1, 0.9])
    g1 /= np.linalg.norm(g1)
    g2 = np.cross(m, g1)
    w = rng.uniform(0.2, 0.6)          # rad per frame
    frames = []
    for k in range(n_frames):
        s = k / (n_frames - 1)
        uv = np.array([60 + 520 * s, 420 - 1440 * s * (1 - s)])
        n = math.cos(psi) * m + math.sin(psi) * (math.cos(w * k) * g1 + math.sin(w * k) * g2)
        c = cam.rays(uv[None])[0]
        c = c * dist / -c[2]
        if abs(n @ c) / np.linalg.norm(c) < 0.15:      # nearly edge-on: not fitted well
            continue
        if orthographic:
            s_px = f / dist
            eo = project_disk(n, RADIUS * s_px, tuple(uv))
            ei = project_disk(n, RADIUS * RATIO * s_px, tuple(uv))
        else:
            eo = cam.ellipse_of_circle(c, n, RADIUS)
            ei = cam.ellipse_of_circle(c, n, RADIUS * RATIO)
        vis = n if n @ c < 0 else -n
        frames.append((perturb(eo, rng), perturb(ei, rng), vis, eo))
    return cam, frames


def angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(u @ v)))))


def time_decisions(dirs: list[str], repeat: int) -> None:
    """Best-of-`repeat` wall time of decide_camera on each measured toss (module docstring)."""
    from pathlib import Path

    from coinvision.camera.decide import decide_camera
    from coinvision.ingest.toss import open_toss
    from coinvision.measure.frame import measure_frames
    from coinvision.pipeline import stage_configs
    from coinvision.pipeline_config import load_pipeline

    pipe = load_pipeline("default")
    for d in dirs:
        toss = open_toss(Path(d))
        ms = measure_frames(toss.frames, stage_configs(pipe, toss)[0])
        h, w = toss.frames.shape
        best = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            cam = decide_camera(ms, toss.meta, image_size=(int(w), int(h)))
            best = min(best, time.perf_counter() - t0)
        print(f"{d}: decide_camera {1e3 * best:.1f} ms ({len(ms)} frames, best of {repeat}): "
              f"{cam.text}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tosses", type=int, default=16)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--decide", nargs="+", metavar="TOSS_DIR",
                    help="time the camera decision on these tosses instead")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    if args.decide:
        time_decisions(args.decide, args.repeat)
        return
    rng = np.random.default_rng(args.seed)

    rel, zs, err_est, err_true, bias, tilt_fixed, tilt_wrong = [], [], [], [], [], 0, 0
    sens, sens_polar = [], []
    n_total = 0
    t_focal = t_pose = t_tilt = t_bias = 0.0
    for _ in range(args.tosses):
        cam, frames = toss(rng, args.frames)
        pairs = [(eo, ei) for eo, ei, _, _ in frames]
        t0 = time.perf_counter()
        est = estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=RATIO)
        t_focal += time.perf_counter() - t0
        rel.append((est.f_px - cam.f_px) / cam.f_px)
        zs.append((est.f_px - cam.f_px) / est.se_f_px)
        cam_est = PinholeCamera(est.f_px, cam.u0, cam.v0)
        t0 = time.perf_counter()
        bias.extend(orthographic_bias_deg(cam, [eo for eo, _ in pairs],
                                          [ei for _, ei in pairs], ratio=RATIO))
        t_bias += time.perf_counter() - t0
        for eo, ei, vis, exact in frames:
            n_total += 1
            t0 = time.perf_counter()
            pose = concentric_pose(eo, ei, cam_est, radius_outer=RADIUS, ratio=RATIO)
            t_pose += time.perf_counter() - t0
            err_est.append(angle_deg(pose.normal, vis))
            exact_pose = concentric_pose(eo, ei, cam, radius_outer=RADIUS, ratio=RATIO)
            err_true.append(angle_deg(exact_pose.normal, vis))
            off = concentric_pose(eo, ei, PinholeCamera(1.01 * cam.f_px, cam.u0, cam.v0),
                                  radius_outer=RADIUS, ratio=RATIO)
            sens.append(angle_deg(off.normal, exact_pose.normal))
            sens_polar.append(angle_deg(off.polar_normal, exact_pose.polar_normal))
            t0 = time.perf_counter()
            tr = resolve_tilt(eo, ei, ratio=RATIO)
            t_tilt += time.perf_counter() - t0
            cands = normal_candidates_array(exact.b / exact.a, exact.theta)[0][:2]
            true_row = int(np.argmax(cands @ vis))
            if tr.confident:
                tilt_fixed += 1
                tilt_wrong += int(tr.candidate_index != true_row)
    rel_a, zs_a = np.abs(rel), np.array(zs)
    print(f"perspective tosses: {args.tosses} × ≤{args.frames} frames ({n_total} frames)")
    print(f"  focal length |Δf|/f: median {np.median(rel_a):.4f}, max {rel_a.max():.4f}; "
          f"z = Δf/se: sd {zs_a.std():.2f}, max |z| {np.abs(zs_a).max():.2f}")
    print(f"  per-frame normal error (concentric pose), estimated f: median "
          f"{np.median(err_est):.3f}°, 95% {np.percentile(err_est, 95):.3f}°; true f: median "
          f"{np.median(err_true):.3f}°")
    print(f"  normal change for a 1% error in f: median {np.median(sens):.3f}°, max "
          f"{np.max(sens):.3f}° (polar normal Pᵀl: median {np.median(sens_polar):.3f}°, "
          f"max {np.max(sens_polar):.3f}°)")
    print(f"  orthographic bias (Lemma 1 on the rim vs the pair's normal): median "
          f"{np.median(bias):.2f}°, max {np.max(bias):.2f}°")
    print(f"  tilt fixed in one frame (|z| >= 3): {tilt_fixed / n_total:.1%} of frames, "
          f"wrong among those: {tilt_wrong}")
    n_orth, bounds = 0, []
    for _ in range(args.tosses):
        cam, frames = toss(rng, args.frames, orthographic=True)
        est = estimate_focal_length([(eo, ei) for eo, ei, _, _ in frames],
                                    principal_point=(cam.u0, cam.v0), ratio=RATIO)
        n_orth += int(est.orthographic)
        bounds.append(est.f_lower_bound_px)
    print(f"orthographic tosses: {n_orth}/{args.tosses} said orthographic; f lower bound "
          f"median {np.median(bounds):.0f} px")
    print(f"time per frame: estimate_focal_length {1e3 * t_focal / n_total:.2f} ms, "
          f"concentric_pose {1e3 * t_pose / n_total:.3f} ms, resolve_tilt "
          f"{1e3 * t_tilt / n_total:.2f} ms, orthographic_bias_deg "
          f"{1e3 * t_bias / n_total:.3f} ms")


if __name__ == "__main__":
    main()

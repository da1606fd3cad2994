"""Real-looking scenes around the rendered coin: backdrops, light, shadow, a hand, whole clips.

:func:`render_scene` renders a toss like :func:`coinvision.synth.render.render_toss` and adds
what real footage has (every option off by default, :class:`SceneParams`):

- **backdrops** drawn procedurally from the seed: ``wood`` (grain with dark streaks), ``brick``
  (bricks of random grey in light mortar), ``desk`` (a cluttered desk: papers, pens and dark
  round objects as dark as the coin);
- a **cast shadow** of the coin on the backdrop (its silhouette, offset and blurred);
- a **hand** (a simple dark shape: palm and arm reaching up from the bottom edge) that holds
  the coin for ``hold_frames`` frames, lets it go, and catches it for the last
  ``catch_frames`` frames: the clip is then ``hold_frames + n_frames + catch_frames`` long and
  the coin rests (frozen at its release / catch pose) while held;
- **uneven light**: a ``side`` lamp (brightness growing exponentially across the image, the
  coin's far side ``light_ratio`` times brighter than its near side) or a ``point`` lamp
  (brightest at a point beside the coin, the same ratio across the coin); **glossy paint** (a
  specular glare spot on the coin whenever its normal bisects lamp and camera);
- **flicker** (a global gain 1 + A·sin(2π·f·t)) and **vignetting** (1 − V·(r/r_corner)²);
- **defocus** (a Gaussian blur of the whole frame); long exposure is ``RenderParams.blur``
  (up to 1, the whole frame interval).

Truth: ``truth.json`` gains ``scene`` (every parameter), ``flight`` (``first_frame``,
``last_frame``: the first and last frame of the free flight in which the coin is wholly in
the image and not touched by the hand; ``release_t``, ``end_t``: their clip times, s;
``end``: ``catch``, ``left_frame`` or ``clip_end``) and per frame ``in_flight`` (the coin is
free), ``hand`` (the hand touches the coin) and ``gain`` (flicker). docs/truth-json.md has
the fields.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import cv2
import numpy as np

from coinvision.synth import render as _r
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams
from coinvision.synth.simulate import TossParams

BACKDROPS = ("none", "wood", "brick", "desk")
LIGHTS = ("even", "side", "point")


@dataclass(frozen=True)
class SceneParams:
    """What surrounds the coin. Grey levels on the 8-bit scale; all off by default.

    Parameters
    ----------
    backdrop : {"none", "wood", "brick", "desk"}
        Procedural backdrop ("none": ``RenderParams.background``).
    shadow : float
        Darkening of the backdrop in the coin's cast shadow, in [0, 1) (0: no shadow).
    shadow_offset_px : tuple of float
        The shadow's offset (du, dv) from the coin, px.
    shadow_blur_px : float
        Gaussian σ of the shadow's penumbra, px.
    hold_frames, catch_frames : int
        Frames with the coin held before the release and after the catch (0: no hand then).
    hand_grey : float
        The hand's grey level.
    light : {"even", "side", "point"}
    light_ratio : float
        Brightness of the coin's brighter side over its darker side (≥ 1).
    light_angle : float
        Image direction toward the lamp, rad from +u toward +v.
    gloss : float
        Peak grey added by the glare spot (0: matte paint).
    flicker, flicker_hz : float
        Relative amplitude of the global gain's oscillation and its frequency (mains: 100 Hz).
    vignetting : float
        Relative darkening in the image corners, in [0, 1).
    defocus_px : float
        Gaussian σ of the defocus blur, px (0: sharp).
    """

    backdrop: Literal["none", "wood", "brick", "desk"] = "none"
    shadow: float = 0.0
    shadow_offset_px: tuple[float, float] = (10.0, 14.0)
    shadow_blur_px: float = 3.0
    hold_frames: int = 0
    catch_frames: int = 0
    hand_grey: float = 60.0
    light: Literal["even", "side", "point"] = "even"
    light_ratio: float = 1.0
    light_angle: float = 0.0
    gloss: float = 0.0
    flicker: float = 0.0
    flicker_hz: float = 100.0
    vignetting: float = 0.0
    defocus_px: float = 0.0

    def __post_init__(self) -> None:
        if self.backdrop not in BACKDROPS:
            raise ValueError(f"backdrop must be one of {', '.join(BACKDROPS)}, "
                             f"got {self.backdrop!r}")
        if self.light not in LIGHTS:
            raise ValueError(f"light must be one of {', '.join(LIGHTS)}, got {self.light!r}")
        if not 0.0 <= self.shadow < 1.0:
            raise ValueError(f"shadow must be in [0, 1), got {self.shadow!r}")
        if not 0.0 <= self.vignetting < 1.0:
            raise ValueError(f"vignetting must be in [0, 1), got {self.vignetting!r}")
        if not 0.0 <= self.flicker < 1.0:
            raise ValueError(f"flicker must be in [0, 1), got {self.flicker!r}")
        if not self.light_ratio >= 1.0:
            raise ValueError(f"light_ratio must be >= 1, got {self.light_ratio!r}")
        for name in ("gloss", "defocus_px", "shadow_blur_px", "flicker_hz"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("hold_frames", "catch_frames"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {v!r}")

    @property
    def hand(self) -> bool:
        """Whether a hand holds or catches the coin."""
        return self.hold_frames > 0 or self.catch_frames > 0


# ------------------------------------------------------------------------------ backdrops
def _smooth_noise(rng: np.random.Generator, h: int, w: int, cell: int) -> np.ndarray:
    """Band-limited noise in [−1, 1] with features ≈ ``cell`` px."""
    coarse = rng.standard_normal((h // cell + 3, w // cell + 3))
    up = cv2.resize(coarse, (w + 2 * cell, h + 2 * cell), interpolation=cv2.INTER_CUBIC)
    up = up[cell:cell + h, cell:cell + w]
    return up / max(float(np.abs(up).max()), 1e-9)


def make_backdrop(kind: str, height: int, width: int, rng: np.random.Generator,
                  *, scale_px: float = 40.0) -> np.ndarray:
    """A procedural backdrop, float grey levels (height, width).

    ``scale_px`` sets the size of its features (bricks ≈ 1.2 × 0.5 of it, grain spacing
    ≈ 0.2 of it); pass the coin's image diameter.
    """
    h, w = height, width
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    if kind == "wood":
        warp = 0.6 * scale_px * _smooth_noise(rng, h, w, max(int(scale_px), 4))
        period = max(0.2 * scale_px, 3.0)
        phase = (vv + 0.15 * uu + warp) / period
        rings = 0.5 + 0.5 * np.sin(2 * math.pi * phase)
        streak = np.clip((rings - 0.8) / 0.2, 0.0, 1.0) ** 2   # the dark late wood
        fine = _smooth_noise(rng, h, w, 2)
        return 200.0 + 20.0 * _smooth_noise(rng, h, w, max(int(2 * scale_px), 4)) \
            - 80.0 * streak - 12.0 * rings + 5.0 * fine
    if kind == "brick":
        bh, bw = max(0.5 * scale_px, 6.0), max(1.2 * scale_px, 12.0)
        row = np.floor(vv / bh)
        shift = (row % 2) * 0.5 * bw
        col = np.floor((uu + shift) / bw)
        n_r, n_c = int(row.max()) + 1, int(col.max()) + 2
        greys = rng.uniform(150.0, 205.0, size=(n_r, n_c))
        img = greys[row.astype(int), col.astype(int)]
        fv, fu = vv - row * bh, (uu + shift) - col * bw
        mortar = (fv < 2.0) | (fu < 2.0)
        img = np.where(mortar, 230.0, img)
        return img + 10.0 * _smooth_noise(rng, h, w, 3)
    if kind == "desk":
        img = 185.0 + 12.0 * _smooth_noise(rng, h, w, max(int(2 * scale_px), 4))
        n_items = int(rng.integers(8, 14))
        for _ in range(n_items):
            kind_i = rng.integers(3)
            cu, cv = rng.uniform(0, w), rng.uniform(0, h)
            grey = float(rng.choice([40.0, 90.0, 140.0, 230.0, 245.0]))
            if kind_i == 0:          # a paper
                a, b = rng.uniform(0.6, 1.6, 2) * scale_px
                ang = rng.uniform(0, math.pi)
                mask = (np.abs((uu - cu) * math.cos(ang) + (vv - cv) * math.sin(ang)) < a) & \
                    (np.abs(-(uu - cu) * math.sin(ang) + (vv - cv) * math.cos(ang)) < b)
                grey = float(rng.choice([225.0, 240.0, 250.0]))
            elif kind_i == 1:        # a pen
                ang = rng.uniform(0, math.pi)
                length = rng.uniform(0.8, 2.0) * scale_px
                p = (cu, cv)
                q = (cu + length * math.cos(ang), cv + length * math.sin(ang))
                mask = _r._capsule_sdf(uu, vv, p, q, 0.06 * scale_px + 1.0) < 0
            else:                    # a dark round object (a cap, a button)
                rad = rng.uniform(0.15, 0.45) * scale_px
                mask = np.hypot(uu - cu, vv - cv) < rad
                grey = float(rng.choice([35.0, 50.0, 70.0]))
            img = np.where(mask, grey, img)
        return cv2.GaussianBlur(img, (0, 0), 0.7)
    raise ValueError(f"unknown backdrop {kind!r}")


# ------------------------------------------------------------------------------ light
def _light_field(shape: tuple[int, int], centre: tuple[float, float], r_img: float,
                 sp: SceneParams) -> np.ndarray | None:
    """Multiplicative illumination of the coin over the image, normalised to 1 at ``centre``
    (None for even light): the coin's far side is ``light_ratio`` × its near side."""
    if sp.light == "even" or sp.light_ratio == 1.0:
        return None
    h, w = shape
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    du, dv = math.cos(sp.light_angle), math.sin(sp.light_angle)
    k = math.log(sp.light_ratio)
    if sp.light == "side":
        x = ((uu - centre[0]) * du + (vv - centre[1]) * dv) / (2.0 * r_img)
        return np.exp(k * x)
    # point lamp at distance 2 r beside the coin: brightness ∝ 1/(d² + z²), z chosen so that
    # the two ends of the diameter toward it differ by light_ratio
    lu, lv = centre[0] + 2.0 * r_img * du, centre[1] + 2.0 * r_img * dv
    # (9 + z²)/(1 + z²) = ratio, distances in r units (near end 1 r, far end 3 r)
    z2 = max((9.0 - sp.light_ratio) / (sp.light_ratio - 1.0), 0.05)
    d2 = ((uu - lu) ** 2 + (vv - lv) ** 2) / (r_img * r_img)
    return (4.0 + z2) / (d2 + z2)


def _glare(box: tuple[int, int, int, int], normal: np.ndarray, centre_px: tuple[float, float],
           r_img: float, sp: SceneParams) -> np.ndarray:
    """Additive glare over ``box`` (grey levels): a spot toward the lamp on the face, as bright
    as the specular term max(0, N·H)^20 (H the half vector of lamp and camera)."""
    x0, y0, x1, y1 = box
    lamp = np.array([math.cos(sp.light_angle), -math.sin(sp.light_angle), 1.0])
    half = lamp / np.linalg.norm(lamp) + np.array([0.0, 0.0, 1.0])
    half /= np.linalg.norm(half)
    spec = abs(float(np.dot(normal, half))) ** 20
    su = centre_px[0] + 0.35 * r_img * math.cos(sp.light_angle)
    sv = centre_px[1] + 0.35 * r_img * math.sin(sp.light_angle)
    vv, uu = np.mgrid[y0:y1, x0:x1].astype(float)
    s2 = (0.3 * r_img) ** 2
    return sp.gloss * spec * np.exp(-((uu - su) ** 2 + (vv - sv) ** 2) / (2.0 * s2))


# ------------------------------------------------------------------------------ the hand
def _draw_hand(img: np.ndarray, cu: float, bottom: float, r_img: float, gap: float,
               grey: float) -> np.ndarray:
    """Composite the hand below the coin (centred at u = ``cu``, its image's lowest point at
    v = ``bottom``) onto ``img``; its coverage.

    The palm (a disk of radius r) sits with its top ``gap`` px below the coin's lowest point
    (gap < 0: it overlaps the coin's lower part); the arm reaches down past the image's
    bottom edge.
    """
    h, w = img.shape
    pv = bottom + r_img + gap
    top = pv - 1.3 * r_img
    if top >= h:
        return np.zeros_like(img)
    y0 = max(0, math.floor(top) - 1)
    vv, uu = np.mgrid[y0:h, 0:w].astype(float)
    palm = _r._capsule_sdf(uu, vv, (cu - 0.3 * r_img, pv), (cu + 0.3 * r_img, pv), r_img)
    arm = _r._capsule_sdf(uu, vv, (cu, pv), (cu + 0.6 * r_img, h + 4.0 * r_img), 0.8 * r_img)
    thumb = _r._capsule_sdf(uu, vv, (cu - 0.9 * r_img, pv - 0.2 * r_img),
                            (cu - 1.3 * r_img, pv - 0.9 * r_img), 0.22 * r_img)
    sdf = np.minimum(np.minimum(palm, arm), thumb)
    cov = np.clip(0.5 - sdf, 0.0, 1.0)
    full = np.zeros_like(img)
    full[y0:, :] = cov
    img[y0:, :] += cov * (grey - img[y0:, :])
    return full


# ------------------------------------------------------------------------------ the clip
def render_scene(toss: TossParams | None = None, camera: CameraParams | None = None,
                 render: RenderParams | None = None, scene: SceneParams | None = None, *,
                 seed: int = 0) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Render a toss in a scene: its frames and their truth.

    Parameters
    ----------
    toss, camera, render : as :func:`coinvision.synth.render.render_toss`
        ``toss.n_frames`` is the number of frames of free flight.
    scene : SceneParams
    seed : int
        Seed of everything random (backdrop, texture, flicker phase, sensor noise).

    Returns
    -------
    frames : list of numpy.ndarray
        ``hold_frames + toss.n_frames + catch_frames`` grey images (uint8, or uint16).
    truth : dict
        :func:`render_toss`'s truth (per frame and top level) plus ``scene``, ``flight`` and,
        per frame, ``in_flight``, ``hand``, ``gain`` (module docstring; docs/truth-json.md).
    """
    toss = toss or TossParams()
    camera = camera or CameraParams()
    render = render or RenderParams()
    scene = scene or SceneParams()
    coin = toss.coin
    motion = _r.camera_motion(toss, camera)
    target = camera.target
    ss_bg, ss_noise, ss_scene = np.random.SeedSequence(int(seed)).spawn(3)
    rng_scene = np.random.default_rng(ss_scene)
    h, w = camera.height, camera.width
    r_img = coin.radius_mm * camera.px_per_mm_at(target)
    if scene.backdrop == "none":
        background = _r.make_background(camera, render, np.random.default_rng(ss_bg))
    else:
        background = make_backdrop(scene.backdrop, h, w, np.random.default_rng(ss_bg),
                                   scale_px=2.0 * r_img)
    noise_rng = np.random.default_rng(ss_noise)
    vignette = _vignette(h, w, scene.vignetting) if scene.vignetting > 0 else None
    flicker_phase = float(rng_scene.uniform(0, 2 * math.pi))
    exposure = render.blur / toss.fps
    n_hold, n_fl, n_catch = int(scene.hold_frames), toss.n_frames, int(scene.catch_frames)
    n_total = n_hold + n_fl + n_catch
    flight_clip = toss.clip_times
    # the lamp field is fixed in the image: centred on the clip's mean coin position
    t_mid = float(motion.clip_flight_times(flight_clip[n_fl // 2]))
    c_mid = camera.project(motion.centre(t_mid) + target)
    light = _light_field((h, w), (float(c_mid[0]), float(c_mid[1])), r_img, scene)
    frames: list[np.ndarray] = []
    records: list[dict[str, Any]] = []
    for k in range(n_total):
        j = min(max(k - n_hold, 0), n_fl - 1)
        held = k < n_hold or k >= n_hold + n_fl
        t = float(motion.clip_flight_times(flight_clip[j]))
        centre = motion.centre(t) + target
        nsub = 1 if held else _r._n_subframes(motion, t, camera, render, centre, exposure)
        _times, poses = _r.exposure_poses(motion, t, nsub, exposure, coin, camera)
        bounds = np.array([_r._silhouette_bounds(p) for p in poses])
        box = _r._pixel_box((bounds[:, 0].min(), bounds[:, 1].min(), bounds[:, 2].max(),
                             bounds[:, 3].max()), w, h)
        img = background.copy()
        cu, cv = (float(x) for x in camera.project(centre))
        alpha_full = _composite_coin(img, poses, box, motion.rotation(t)[:, 2], (cu, cv),
                                     r_img, light, coin, camera, render, scene)
        touched = False
        if scene.hand:
            gap = _hand_gap(k, n_hold, n_fl, n_catch, r_img, toss.fps)
            if gap is not None:
                cov = _draw_hand(img, cu, float(bounds[:, 3].max()), r_img, gap,
                                 scene.hand_grey)
                touched = bool(np.any((cov > 0) & (alpha_full > 0)))
        gain = 1.0 + scene.flicker * math.sin(2 * math.pi * scene.flicker_hz * k / toss.fps
                                              + flicker_phase)
        if vignette is not None:
            img *= vignette
        img *= gain
        if scene.defocus_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), scene.defocus_px)
        if render.noise_sigma > 0:
            img += render.noise_sigma * noise_rng.standard_normal(img.shape)
        frames.append(_r._quantise(img, render.bit_depth))
        rec: dict[str, Any] = {"frame": k, "t": k / toss.fps, "t_flight": t}
        rec.update(_r.pose_truth(motion.rotation(t), centre, coin=coin, camera=camera,
                                 render=render))
        rec["alpha"] = float(motion.alpha(t))
        rec["occluded"] = touched
        rec["n_subframes"] = nsub
        rec["in_flight"] = not held and not touched
        rec["hand"] = touched
        rec["gain"] = gain
        records.append(rec)
    truth = _r._plain({
        **_r.truth_header(toss, camera, render, motion, seed=seed, n_frames=n_total),
        "scene": asdict(scene),
        "flight": _flight_span(records, toss.fps),
        "frames": records,
    })
    return frames, truth


def _vignette(h: int, w: int, amount: float) -> np.ndarray:
    """The (h, w) vignetting gain 1 − amount·(r/r_corner)², r from the image centre, px."""
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    rr2 = ((uu - (w - 1) / 2) ** 2 + (vv - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2
                                                               + ((h - 1) / 2) ** 2)
    return 1.0 - amount * rr2


def _composite_coin(img: np.ndarray, poses: list[Any], box: tuple[int, int, int, int],
                    normal: np.ndarray, centre_px: tuple[float, float], r_img: float,
                    light: np.ndarray | None, coin: Any, camera: CameraParams,
                    render: RenderParams, scene: SceneParams) -> np.ndarray:
    """Draw the coin over ``img`` (in place) inside ``box``: glare, lamp, its cast shadow.

    Parameters
    ----------
    img : numpy.ndarray
        (h, w) float grey frame, the backdrop so far.
    poses : list
        The exposure's sub-frame poses (:func:`coinvision.synth.render.exposure_poses`).
    box : (int, int, int, int)
        (x0, y0, x1, y1) px, the coin's pixel box (nothing drawn if empty).
    normal : numpy.ndarray
        (3,) the heads normal at the frame's time, camera frame (for the glare).
    centre_px : (float, float)
        The coin centre's image (u, v), px; ``r_img`` its image radius, px.
    light : numpy.ndarray or None
        (h, w) lamp gain (:func:`_light_field`).

    Returns
    -------
    numpy.ndarray
        (h, w) the coin's coverage 0..1 (all 0 outside ``box``).
    """
    h, w = img.shape
    x0, y0, x1, y1 = box
    alpha_full = np.zeros((h, w))
    if not (x1 > x0 and y1 > y0):
        return alpha_full
    acc_p, alpha = _r.coin_layer(poses, box, coin, camera, render)
    if scene.gloss > 0:
        acc_p = acc_p + alpha * _glare(box, normal, centre_px, r_img, scene)
    if light is not None:
        acc_p = acc_p * light[y0:y1, x0:x1]
    alpha_full[y0:y1, x0:x1] = alpha
    if scene.shadow > 0:
        du, dv = scene.shadow_offset_px
        mat = np.float32([[1, 0, du], [0, 1, dv]])
        sh = cv2.warpAffine(alpha_full, mat, (w, h))
        if scene.shadow_blur_px > 0:
            sh = cv2.GaussianBlur(sh, (0, 0), scene.shadow_blur_px)
        img *= 1.0 - scene.shadow * sh
    img[y0:y1, x0:x1] = acc_p + (1.0 - alpha) * img[y0:y1, x0:x1]
    return alpha_full


def _flight_span(records: list[dict[str, Any]], fps: float) -> dict[str, Any] | None:
    """truth.json's ``flight``: the first run of free, wholly visible frames (None: none).

    ``first_frame``, ``last_frame``; ``release_t``, ``end_t`` (s, clip clock at ``fps``);
    ``end``: ``clip_end``, ``left_frame`` or ``catch``.
    """
    n_total = len(records)
    fl = [r["frame"] for r in records if r["in_flight"] and r["in_frame"]]
    if not fl:
        return None
    first = fl[0]
    last = first
    while last + 1 < n_total and records[last + 1]["in_flight"] \
            and records[last + 1]["in_frame"]:
        last += 1
    if last == n_total - 1:
        end = "clip_end"
    elif not records[last + 1]["in_frame"] and records[last + 1]["in_flight"]:
        end = "left_frame"
    else:
        end = "catch"
    return {"first_frame": first, "last_frame": last, "release_t": first / fps,
            "end_t": last / fps, "end": end}


def _hand_gap(k: int, n_hold: int, n_fl: int, n_catch: int, r_img: float,
              fps: float) -> float | None:
    """The palm's gap below the coin in frame ``k`` (px; < 0 overlapping), None: no hand.

    Held: overlapping the coin's lower edge by 0.3 r. In flight the hand drops away from the
    release (0.25 r px per frame at 600 fps, scaled by the frame rate) and comes back for the catch
    the same way; it starts and ends a third of a radius clear of the coin.
    """
    if k < n_hold or k >= n_hold + n_fl:
        return -0.3 * r_img
    j = k - n_hold
    speed = 0.25 * r_img * 600.0 / fps
    since = j if n_hold > 0 else math.inf
    until = (n_fl - 1 - j) if n_catch > 0 else math.inf
    d = min(since, until)
    if not math.isfinite(d):
        return None
    return 0.35 * r_img + speed * d

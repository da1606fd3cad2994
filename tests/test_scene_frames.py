"""Frames on textured backdrops (issue 13): the face read right, frames kept, the window.

Small renders of the scenes study's draw (pipelines/studies/scenes.py), a few frames each.
"""

from __future__ import annotations

from coinvision.measure.background import choose_segmentation
from coinvision.measure.config import MeasureConfig
from coinvision.measure.frame import measure_frames
from coinvision.synth.scene import render_scene
from pipelines.studies.scenes import condition_params


class _Frames:
    """The rendered frames as the pipeline's sequence (index, t, image)."""

    def __init__(self, images, fps):
        self.images, self.fps = images, fps

    def __len__(self):
        return len(self.images)

    def __getitem__(self, i):
        return type("F", (), {"index": i, "t": i / self.fps, "image": self.images[i]})()

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def _scene(cond: str, seed: int):
    toss, camera, render, scene = condition_params(cond, seed, size=(320, 240),
                                                   coin_px=(60.0, 120.0))
    frames, truth = render_scene(toss, camera, render, scene, seed=seed)
    return _Frames(frames, toss.fps), truth

def _all_measured_as_truth(ms, truth, tol_px: float = 0.15) -> None:
    """Every frame measured, its mid-plane ellipse (else the rim) within ``tol_px`` of the
    truth's in centre and axes."""
    assert all(m.usable for m in ms), [m.reason for m in ms if not m.usable]
    for m in ms:
        t = truth["frames"][m.frame]["rim"]
        e = (m.rim_mid or m.rim).ellipse
        assert abs(e.cx - t["cx"]) < tol_px and abs(e.cy - t["cy"]) < tol_px, m.frame
        assert abs(e.a - t["a"]) < tol_px and abs(e.b - t["b"]) < tol_px, m.frame



def test_black_tails_on_wood_is_not_read_as_heads():
    # scenes study, wood seed 2 (marker painted on heads, black tails): where the wood's dark
    # grain lines cross the coin's grey rim band, the outline found in the flattened frame
    # cut the band into short pieces, which the marker search took for the marker on 5 of
    # the 26 first frames' tails faces (heads reported). The face must be read from the
    # fitted silhouette: no tails frame may read heads (the plain wall's behaviour).
    frames, truth = _scene("wood", 2)
    cfg = MeasureConfig()
    choice = choose_segmentation(frames, cfg)
    assert choice.method == "background"
    ms = measure_frames((frames[i] for i in range(26)), cfg, background=choice.model)
    tails = [m for m, f in zip(ms, truth["frames"]) if f["visible_face"] == "tails"
             and m.usable]
    assert len(tails) >= 12
    assert [m.frame for m in tails if m.heads_visible] == []
    heads = [m for m, f in zip(ms, truth["frames"]) if f["visible_face"] == "heads"
             and m.usable]
    assert len(heads) >= 7 and all(m.heads_visible for m in heads)


def test_poor_fit_frame_reports_its_outline():
    # a dark coin 40 px across with a dark bar 10 px wide reaching 60 px below its centre
    # (a held coin: solidity < 0.8): rejected, with the outline's centroid and area (the
    # flight window follows a coin through such frames), here computed from the union
    import numpy as np

    from coinvision.measure.frame import measure_frame

    img = np.full((120, 160), 200, np.uint8)
    vv, uu = np.mgrid[0:120, 0:160]
    dark = (np.hypot(uu - 80, vv - 40) < 20) | ((np.abs(uu - 80) < 5) & (vv > 40) & (vv < 100))
    img[dark] = 30
    m = measure_frame(img)
    assert "occluded_or_poor_fit" in m.flags and m.rim is None
    u, v, area = m.outline
    cu, cv = float(uu[dark].mean()), float(vv[dark].mean())
    # the pixel outline runs through the boundary pixels' centres: about half a pixel
    # inside the drawn edge, so the area is short by ≈ ½·perimeter (≈ 120 px² here)
    assert abs(u - cu) < 0.5 and abs(v - cv) < 1.0
    assert 0.85 * dark.sum() < area < dark.sum()
    clean = measure_frame(np.where(np.hypot(uu - 80, vv - 40) < 20, 30, 200).astype(np.uint8))
    assert clean.usable and clean.outline is None


def test_rim_band_against_light_bricks_is_kept_in_the_outline():
    # scenes study, brick seed 1, frames 14-19: against the flattened frame the rim band in
    # front of a light brick fell above the threshold and in front of a darker one below,
    # so the outline jumped between the face's edge and the band's (rim rms 0.5-1.4 px,
    # rejected). Grown over the band, the outline fits: every frame is measured, and its
    # mid-plane ellipse is the truth's as closely as on a plain wall (the same toss's fits
    # there are within 0.04 px of it; 0.15 px allows 4x that for the noise)
    frames, truth = _scene("brick", 1)
    cfg = MeasureConfig()
    choice = choose_segmentation(frames, cfg)
    assert choice.method == "background"
    ms = measure_frames((frames[i] for i in range(14, 20)), cfg, background=choice.model)
    _all_measured_as_truth(ms, truth)


def test_rim_band_against_bricks_is_kept_in_the_thresholds_outline():
    # scenes study, brick seed 12 (the threshold chosen: it finds the coin in every sample
    # frame), frames 25-27: as against the flattened frame above, the band in front of the
    # light and the darker bricks fell on either side of Otsu's level (rim rms 1.2-1.8 px,
    # rejected). Grown over the band below 0.8 of the light class, every frame is
    # measured, its mid-plane ellipse as close to the truth as above (0.15 px)
    frames, truth = _scene("brick", 12)
    cfg = MeasureConfig()
    assert choose_segmentation(frames, cfg).method == "threshold"
    ms = measure_frames((frames[i] for i in range(25, 28)), cfg)
    _all_measured_as_truth(ms, truth)

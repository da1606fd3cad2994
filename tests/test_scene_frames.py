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

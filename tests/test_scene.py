"""The scene renderer (coinvision.synth.scene): backdrops, light, flicker, the hand, truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams
from coinvision.synth.scene import SceneParams, _light_field, make_backdrop, render_scene
from coinvision.synth.simulate import TossParams

SMALL = CameraParams(width=200, height=160, scale_px_per_mm=40.0 / 30.6)
FAST = RenderParams(supersample=2, noise_sigma=1.0)


@pytest.mark.parametrize("kw", [dict(backdrop="marble"), dict(light="sun"), dict(shadow=1.0),
                                dict(light_ratio=0.9), dict(hold_frames=-1),
                                dict(catch_frames=1.5), dict(vignetting=1.2),
                                dict(defocus_px=-1.0)])
def test_scene_params_reject_bad_values(kw):
    with pytest.raises(ValueError):
        SceneParams(**kw)


@pytest.mark.parametrize("kind", ["wood", "brick", "desk"])
def test_backdrops_are_seeded_and_textured(kind):
    a = make_backdrop(kind, 120, 160, np.random.default_rng(1), scale_px=40)
    b = make_backdrop(kind, 120, 160, np.random.default_rng(1), scale_px=40)
    c = make_backdrop(kind, 120, 160, np.random.default_rng(2), scale_px=40)
    assert a.shape == (120, 160)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # a texture, not a flat wall: grey levels spread by more than sensor noise would
    assert a.std() > 8.0
    assert 0.0 <= a.min() and a.max() <= 255.0


@pytest.mark.parametrize("light", ["side", "point"])
def test_light_field_ratio_across_the_coin(light):
    r = 20.0
    sp = SceneParams(light=light, light_ratio=1.3, light_angle=math.radians(30))
    f = _light_field((200, 240), (120.0, 100.0), r, sp)
    du, dv = math.cos(sp.light_angle), math.sin(sp.light_angle)
    near = f[round(100 + r * dv), round(120 + r * du)]
    far = f[round(100 - r * dv), round(120 - r * du)]
    # the side toward the lamp is brighter by the ratio (pixel rounding: < 1%)
    assert near / far == pytest.approx(1.3, rel=0.01)
    assert f[100, 120] == pytest.approx(1.0, rel=0.01)


def test_whole_clip_truth_hand_and_flight():
    toss = TossParams(n_frames=30, fps=600.0, velocity_mm_s=(300.0, 0.0, 0.0))
    scene = SceneParams(hold_frames=5, catch_frames=4, flicker=0.1, vignetting=0.2)
    frames, truth = render_scene(toss, SMALL, FAST, scene, seed=3)
    assert len(frames) == 39 == truth["n_frames"]
    recs = truth["frames"]
    assert all(r["hand"] for r in recs[:5]) and all(r["hand"] for r in recs[-4:])
    assert not any(r["hand"] for r in recs[5:35])
    fl = truth["flight"]
    assert (fl["first_frame"], fl["last_frame"], fl["end"]) == (5, 34, "catch")
    assert fl["release_t"] == pytest.approx(5 / 600.0)
    # held frames are frozen at the release / catch pose
    assert recs[0]["normal"] == recs[5]["normal"] and recs[-1]["normal"] == recs[34]["normal"]
    # the flicker gain is in the truth and scales the backdrop (a corner away from the coin)
    g = np.array([r["gain"] for r in recs])
    assert g.min() >= 0.9 - 1e-12 and g.max() <= 1.1 + 1e-12 and g.std() > 0.01
    m = np.array([f[:20, :20].mean() for f in frames])
    assert np.corrcoef(m, g)[0, 1] > 0.99
    again, _ = render_scene(toss, SMALL, FAST, scene, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip(frames, again))


def test_no_scene_options_is_a_plain_flight():
    toss = TossParams(n_frames=8)
    frames, truth = render_scene(toss, SMALL, FAST, SceneParams(shadow=0.3), seed=0)
    assert truth["flight"]["first_frame"] == 0 and truth["flight"]["end"] == "clip_end"
    assert truth["scene"]["shadow"] == 0.3 and len(frames) == 8


def test_render_command_scene_options(tmp_path, capsys):
    from coinvision.cli import main
    from coinvision.synth.footage import read_truth

    out = tmp_path / "t"
    assert main(["render", str(out), "--frames", "6", "--size", "160x120", "--supersample", "2",
                 "--backdrop", "brick", "--hold-frames", "2", "--light", "side",
                 "--light-ratio", "1.2", "--disk-grey", "130", "-q"]) == 0
    truth = read_truth(out)
    assert truth["n_frames"] == 8 and truth["scene"]["backdrop"] == "brick"
    assert truth["render"]["inner_grey"] == 130.0
    assert main(["render", str(tmp_path / "u"), "--shadow", "1.5"]) == 2
    assert "shadow" in capsys.readouterr().err

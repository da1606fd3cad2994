"""The flight window of a whole clip (coinvision.measure.flight) and 'no flight found'."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse, EllipseFit
from coinvision.measure.flight import find_flight, mark_outside
from coinvision.measure.types import FrameMeasurement

FPS = 600.0
SIZE = (320, 240)


def _m(k: int, cx: float, cy: float, ratio: float, flags: frozenset = frozenset()):
    e = Ellipse(cx, cy, 30.0, 30.0 * ratio, 0.3)
    return FrameMeasurement(k, k / FPS, rim=EllipseFit(e, 0.1, np.eye(5) * 1e-6, 100, "direct"),
                            flags=flags)


def _rejected(k: int, flag: str = "occluded_or_poor_fit"):
    return FrameMeasurement(k, k / FPS, flags=frozenset({flag}))


def _flying(k: int, k0: int, u0: float = 100.0):
    """A coin spinning at 38 rev/s and drifting 2 px a frame from frame k0."""
    j = k - k0
    return _m(k, u0 + 2.0 * j, 120.0 + 0.01 * j * j,
              0.2 + 0.75 * abs(math.cos(2 * math.pi * 38.0 * j / FPS)))


def test_hold_flight_catch():
    ms = [_rejected(k, "touches_border") for k in range(10)]          # the hand holds it
    ms += [_flying(k, 10) for k in range(10, 60)]
    ms[30] = _rejected(30)                                            # a poor frame in flight
    ms += [_rejected(k, "touches_border") for k in range(60, 70)]     # caught
    fl = find_flight(ms, image_size=SIZE)
    assert (fl.first_frame, fl.last_frame, fl.end) == (10, 59, "catch")
    assert fl.release_t == pytest.approx(10 / FPS) and fl.end_t == pytest.approx(59 / FPS)
    marked = mark_outside(ms, fl)
    assert all("not_in_flight" in m.flags for m in marked[:10] + marked[60:])
    assert not any("not_in_flight" in m.flags for m in marked[10:60])
    assert not any(m.usable for m in marked[:10])


def test_static_coin_on_the_hand_is_not_flight():
    ms = [_m(k, 100.0 + 0.05 * (k % 2), 150.0, 0.5) for k in range(20)]   # held, measured
    ms += [_flying(k, 20) for k in range(20, 50)]
    ms += [_m(k, 160.0, 150.0, 0.6) for k in range(50, 60)]               # at rest again
    fl = find_flight(ms, image_size=SIZE)
    # the first moving frame is the one after the release (the release frame itself still
    # has the held pose): within one frame
    assert fl.first_frame in (20, 21) and fl.last_frame in (49, 50)
    assert fl.end == "catch"


def test_left_frame_and_clip_end():
    ms = [_flying(k, 0, u0=200.0) for k in range(50)]       # reaches u = 298 (+ a = 30)
    ms += [_rejected(k, "touches_border") for k in range(50, 55)]
    ms += [_rejected(k, "no_coin") for k in range(55, 60)]
    fl = find_flight(ms, image_size=SIZE)
    assert (fl.first_frame, fl.last_frame, fl.end) == (0, 49, "left_frame")
    ms = [_rejected(0)] + [_flying(k, 0) for k in range(1, 40)] + [_rejected(40)]
    fl = find_flight(ms, image_size=SIZE)
    # a clip that starts and ends in flight: the rejected first and last frames belong to it
    assert (fl.first_frame, fl.last_frame, fl.end) == (0, 40, "clip_end")


def test_no_flight():
    assert find_flight([_m(k, 100.0, 100.0, 0.5) for k in range(30)], image_size=SIZE) is None
    assert find_flight([_rejected(k) for k in range(30)], image_size=SIZE) is None


def test_cli_no_flight_found_is_exit_1(tmp_path, capsys):
    from coinvision.cli import main
    from coinvision.synth.footage import toss_meta, write_toss
    from coinvision.synth.render import RenderParams, render_toss
    from coinvision.synth.simulate import TossParams

    frames, truth = render_toss(TossParams(n_frames=20), None, RenderParams(supersample=2),
                                seed=0)
    k = max(range(20), key=lambda i: truth["frames"][i]["rim"]["b"])     # nearest face-on
    rng = np.random.default_rng(0)
    still = [np.clip(frames[k] + rng.normal(0, 1.0, frames[k].shape), 0, 255).astype(np.uint8)
             for _ in range(12)]        # the coin lying still: the same frame, new noise
    truth["frames"] = [truth["frames"][k]] * 12
    write_toss(tmp_path / "still", still, truth, toss_meta(truth))
    assert main([str(tmp_path / "still"), "--no-plots", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no flight found" in err[0]


def _poor(k: int, u: float, v: float, area: float, flag: str = "occluded_or_poor_fit"):
    """A frame rejected as a poor fit whose dark outline is at (u, v) with this area."""
    return FrameMeasurement(k, k / FPS, flags=frozenset({flag}), outline=(u, v, area))


def test_clip_starting_and_ending_near_edge_on_is_flight():
    # scenes study, plain seed 8: a thick coin near edge-on fails the residual test for the
    # clip's first 13 and last 11 frames (more than max_gap): its outline, moving 2 px a
    # frame, says they are still the flight (before: the window was 13-53 of 0-64)
    ms = [_poor(k, 100.0 + 2.0 * (k - 13), 120.0, 900.0 + 40 * (k % 3)) for k in range(13)]
    ms += [_flying(k, 13, u0=100.0) for k in range(13, 54)]
    ms += [_poor(k, 100.0 + 2.0 * (k - 13), 120.0, 900.0 + 40 * (k % 3)) for k in range(54, 65)]
    fl = find_flight(ms, image_size=SIZE)
    assert (fl.first_frame, fl.last_frame, fl.end) == (0, 64, "clip_end")
    # without outlines (as before) the window stays on the measured frames
    bare = [_rejected(m.frame) if m.outline else m for m in ms]
    fl = find_flight(bare, image_size=SIZE)
    assert (fl.first_frame, fl.last_frame) == (13, 53)


def test_poorly_fitted_coin_at_rest_is_not_flight():
    # a coin held still inside the image (the hand's blob spoils the fit: no rim) before the
    # release, and lying still after the catch: its outline does not move, so those frames
    # stay outside the window, however many
    ms = [_poor(k, 100.0 + 0.05 * (k % 2), 150.0, 5000.0) for k in range(20)]
    ms += [_flying(k, 20) for k in range(20, 50)]
    ms += [_poor(k, 162.0, 150.0, 5000.0 + 2.0 * (k % 2)) for k in range(50, 70)]
    fl = find_flight(ms, image_size=SIZE)
    assert fl.first_frame in (20, 21) and fl.last_frame in (49, 50)
    assert fl.end == "catch"


def test_coin_lost_on_a_dark_object_for_a_few_frames_is_still_flight():
    # scenes study, desk seed 2: after frame 36 the coin crosses a dark object as dark as
    # itself: poor fits, two frames with no coin at all, then poor fits and one measured
    # frame up to the clip's end; the outline moves throughout: the flight ends at the clip's
    # end (before: a catch at frame 36 of 70)
    ms = [_flying(k, 0) for k in range(37)]
    for k in range(37, 71):
        u = 100.0 + 2.0 * k
        if k in (50, 51):
            ms.append(_rejected(k, "no_coin"))
        elif k == 60:
            ms.append(_flying(k, 0))
        else:
            ms.append(_poor(k, u, 120.0, 2000.0 + 30.0 * (k % 4)))
    fl = find_flight(ms, image_size=SIZE)
    assert (fl.first_frame, fl.last_frame, fl.end) == (0, 70, "clip_end")
    # the coin lost for more than max_gap frames up to the end: not followed, a catch
    cut = ms[:50] + [_rejected(k, "no_coin") for k in range(50, 71)]
    fl = find_flight(cut, image_size=SIZE)
    assert fl.last_frame == 49 and fl.end == "catch"


def test_coin_grazing_the_catching_hand_for_a_frame_is_still_flight():
    # scenes study, combined seed 12: in frame 73 the coin's outline joins the hand about to
    # catch it (cut by the border), in 74-75 it is free again (poor fits, moving), from 76
    # it is held: the flight ends at 75 (before: at 72)
    ms = [_flying(k, 0) for k in range(69)]
    ms += [_poor(k, 100.0 + 2.0 * k, 120.0, 2000.0 + 30.0 * (k % 4)) for k in range(69, 73)]
    ms += [_rejected(73, "touches_border")]
    ms += [_poor(k, 100.0 + 2.0 * k, 120.0, 2000.0 + 30.0 * (k % 4)) for k in (74, 75)]
    ms += [_rejected(k, "touches_border") for k in range(76, 92)]
    fl = find_flight(ms, image_size=SIZE)
    assert (fl.first_frame, fl.last_frame, fl.end) == (0, 75, "catch")


def test_catch_near_the_border_by_what_the_border_cuts():
    # the coin (a = 30 px) flies to the right border; next the border cuts a dark component:
    # the coin itself leaving (at most its own silhouette, <= pi a^2 = 2827 px^2) is
    # left_frame; a hand holding it (5000 px^2, more than the coin could be) is a catch
    # (scenes study, combined seeds 11 and 13: catches near the border were left_frame)
    fly = [_flying(k, 0, u0=200.0) for k in range(50)]      # reaches u = 298 (+ a = 30)
    for area, end in ((1800.0, "left_frame"), (5000.0, "catch")):
        cut = [FrameMeasurement(k, k / FPS, flags=frozenset({"touches_border"}),
                                outline=(305.0, 120.0, area)) for k in range(50, 60)]
        fl = find_flight(fly + cut, image_size=SIZE)
        assert (fl.last_frame, fl.end) == (49, end)


def test_release_into_edge_on_frames_with_a_poor_fit():
    # scenes study, combined seed 8 and hand seed 102: after the release the coin is near
    # edge-on; the run's first frame has a wild edge-on fit (a = 374 px for a 30 px coin),
    # and the two poorly fitted frames before it move 2 px a frame: the window starts at the
    # release (frame 15), the coin's size taken from the run (before: 0.03 a = 11 px a frame
    # counted as at rest, the window started 3 frames late)
    ms = [_rejected(k, "touches_border") for k in range(15)]
    ms += [_poor(k, 100.0 + 2.0 * (k - 18), 120.0, 900.0) for k in (15, 16, 17)]
    wild = Ellipse(100.0, 120.0, 374.0, 5.0, 0.3)
    ms.append(FrameMeasurement(18, 18 / FPS, rim=EllipseFit(wild, 0.1, np.eye(5) * 1e-6, 100,
                                                            "direct"),
                               flags=frozenset({"edge_on"})))
    ms += [_flying(k, 18) for k in range(19, 60)]
    ms += [_rejected(k, "touches_border") for k in range(60, 70)]
    fl = find_flight(ms, image_size=SIZE)
    assert (fl.first_frame, fl.last_frame, fl.end) == (15, 59, "catch")


def test_outline_stalling_for_one_step_is_still_flight():
    # scenes study, desk seed 2: the coin's outline, half merged with a dark object, barely
    # moves between frames 68 and 69 (0.8 px, 17 px² for a 46 px coin) and moves on to the
    # clip's end at 70: one still step is not a coin at rest (before: the window ended at 67)
    ms = [_flying(k, 0) for k in range(56)]
    for k in range(56, 71):               # more than max_gap poorly fitted frames
        j = 68 if k == 69 else k          # frame 69 repeats frame 68's outline
        ms.append(_poor(k, 100.0 + 2.0 * j, 120.0, 2000.0 + 40.0 * j))
    fl = find_flight(ms, image_size=SIZE)
    assert (fl.first_frame, fl.last_frame, fl.end) == (0, 70, "clip_end")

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

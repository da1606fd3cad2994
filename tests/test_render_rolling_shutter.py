"""The renderer's rolling shutter against global-shutter renders of each row's pose."""

import numpy as np

from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, camera_motion, render_pose, render_toss
from coinvision.synth.simulate import TossParams


def test_each_row_of_a_rolling_shutter_frame_is_that_rows_pose_seen_at_once():
    cam = CameraParams(width=320, height=240, scale_px_per_mm=1.8,
                       rolling_shutter_readout_s=0.004)
    # fast across the image: 4500 px/s, the coin at mid-height read 2 ms after the first row
    # has moved 9 px and turned 27° from the frame-time pose
    toss = TossParams(psi=1.2, rev_s=38.0, m_azimuth=0.2, spin0=3.0, fps=240.0, n_frames=2,
                      velocity_mm_s=(-2500.0, 0.0, 0.0))
    rp = RenderParams(noise_sigma=0.0, background="flat", marker=False, tails="painted")
    frames, truth = render_toss(toss, cam, rp, seed=0)
    motion = camera_motion(toss, cam)
    for k, rec in enumerate(truth["frames"]):
        img = frames[k].astype(float)
        t_rows = rec["t_flight"] + 0.004 * np.arange(cam.height) / (cam.height - 1)
        ref = img.copy()
        covered = np.zeros(cam.height, bool)
        seen = np.flatnonzero(np.any(np.abs(img - rp.background_grey) > 1, axis=1))
        for v in range(max(seen.min() - 10, 0), min(seen.max() + 11, cam.height)):
            row, alpha = render_pose(motion.rotation(t_rows[v]),
                                     motion.centre(t_rows[v]) + cam.target, coin=toss.coin,
                                     camera=cam, render=rp)
            ref[v], covered[v] = row[v], alpha[v].sum() > 0
        assert covered.sum() > 30                          # rows: the coin is in the frame
        diff = np.abs(img - ref)[covered]
        # grey levels: quantisation (0.5) everywhere; an anti-aliased edge pixel may differ
        # where the two renders supersample different pixels (an edge of a row's pose next to
        # a row of another pose): a few in the frame. Clipped to the frame-time pose's box,
        # the coin lost ≈ 90 pixels here.
        assert np.median(diff) <= 0.5
        assert np.count_nonzero(diff > 8) <= 10

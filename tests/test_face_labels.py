"""A toss whose heads and tails no cue tells apart states no labelling (summary.json
``face_labels`` "unknown", frames.csv ``heads_visible`` empty); one with a face cue states it
(docs/camera.md, "Heads and tails with both faces painted"; docs/frames-csv.md)."""

from __future__ import annotations

import numpy as np

from coinvision.ingest.toss import open_toss
from coinvision.pipeline import analyse_toss, face_labels, frames_rows, summary_dict
from coinvision.pipeline_config import load_pipeline
from coinvision.synth.camera import CameraParams
from coinvision.synth.footage import toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams


def _analyse(tmp_path, *, tails: str, marker: bool):
    toss = TossParams(psi=1.2, rev_s=38.0, m_azimuth=0.7, spin0=0.3, fps=600.0, n_frames=40)
    frames, truth = render_toss(toss, CameraParams(scale_px_per_mm=3.0),
                                RenderParams(marker=marker, tails=tails, background="gradient",
                                             noise_sigma=1.5, blur=0.15), seed=7)
    d = tmp_path / f"toss_{tails}_{marker}"
    write_toss(d, frames, truth, toss_meta(truth))
    return analyse_toss(open_toss(d), load_pipeline("default")), truth


def test_no_face_cue_states_no_labelling(tmp_path):
    """Both faces painted, no marker: nothing tells heads from tails, so the toss says
    "unknown" and no frame claims heads or tails; the axis is still right (up to sign)."""
    a, truth = _analyse(tmp_path, tails="painted", marker=False)
    assert a.estimate is not None, a.error
    assert face_labels(a) == "unknown"
    s = summary_dict(a)
    assert s["face_labels"] == "unknown"
    assert s["status"] == "uncertain" and "heads and tails cannot be told apart" in s["error"]
    assert s["start_face_observed"] is None
    rows = frames_rows(a)
    assert all(r["heads_visible"] is None for r in rows)
    # the measure stage itself saw the painted disk (of either face) in many frames
    assert sum(m.heads_visible is True for m in a.measurements) >= 10
    used = [r for r in rows if r["used"]]
    true_n = {f["frame"]: np.asarray(f["normal"]) for f in truth["frames"]}
    cos = [abs(np.dot([r["nx"], r["ny"], r["nz"]], true_n[r["frame"]])) for r in used]
    # 2°: ten times the README's per-frame median on such renders, far below a wrong axis
    assert np.median(np.degrees(np.arccos(np.clip(cos, -1, 1)))) < 2.0


def test_face_cue_states_the_labelling(tmp_path):
    """One face painted (tails black), marker on: the disk tells the faces apart, the toss
    says "known" and frames.csv marks heads and tails frames as the measure stage read them."""
    a, _ = _analyse(tmp_path, tails="black", marker=True)
    assert a.estimate is not None, a.error
    s = summary_dict(a)
    assert s["face_labels"] == "known"
    rows = frames_rows(a)
    hv = [r["heads_visible"] for r in rows]
    assert hv == [m.heads_visible for m in a.measurements]
    assert any(v is True for v in hv) and any(v is False for v in hv)

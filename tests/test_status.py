"""Honest status (coinvision.estimate.status) and the batch's count of uncertain tosses."""

from __future__ import annotations

from types import SimpleNamespace

from coinvision.batch.aggregate import batch_statistics
from coinvision.batch.table import row_from_summary
from coinvision.estimate.status import StatusConfig, toss_status


def _est(**kw):
    base = dict(psi=1.0, psi_ci95=(0.999, 1.001), psi_method="model",
                psi_plane=1.0005, psi_plane_ci95=(0.998, 1.003),
                psi_model=1.0, psi_model_ci95=(0.999, 1.001),
                psi_berry=None, psi_berry_ci95=None, omega_n_rev_s=38.0, frames_used=80)
    base.update(kw)
    return SimpleNamespace(**base)


def test_agreeing_toss_is_ok():
    st = toss_status(_est(), 600.0)
    assert st.status == "ok" and st.error is None


def test_disagreement_beyond_intervals_is_uncertain():
    # plane 0.1 rad off with intervals of ±0.002: far beyond 3 combined se + 0.002
    st = toss_status(_est(psi_plane=1.1), 600.0)
    assert st.status == "uncertain" and "disagree" in st.error
    # the same difference inside wide intervals is not a disagreement
    st = toss_status(_est(psi_plane=1.1, psi_plane_ci95=(0.8, 1.4)), 600.0)
    assert "disagree" not in (st.error or "")


def test_wide_interval_is_uncertain():
    st = toss_status(_est(psi_ci95=(0.8, 1.2), psi_model_ci95=(0.8, 1.2)), 600.0)
    assert st.status == "uncertain" and "interval" in st.error


def test_unreadable_face_is_uncertain():
    st = toss_status(_est(), 600.0, disk_frames=2)
    assert st.status == "uncertain" and "painted disk" in st.error
    assert toss_status(_est(), 600.0, disk_frames=40).status == "ok"


def test_berry_disagreement_counts_too():
    st = toss_status(_est(psi_berry=1.05, psi_berry_ci95=(1.045, 1.055)), 600.0)
    assert st.status == "uncertain" and "berry" in st.error


def test_implausible_or_aliased_spin_and_few_frames():
    # the side-lamp toss: 156.5 rev/s against a true 42
    st = toss_status(_est(omega_n_rev_s=156.5), 600.0)
    assert st.status == "uncertain" and "implausible spin" in st.error
    st = toss_status(_est(omega_n_rev_s=90.0), 240.0)        # 0.375 turns per frame
    assert "aliased" in st.error
    st = toss_status(_est(frames_used=9), 600.0)
    assert "only 9 frames" in st.error
    assert toss_status(_est(frames_used=9), 600.0, StatusConfig(min_frames=5)).status == "ok"


def test_tosses_csv_and_batch_summary_count_uncertain_apart():
    summ = {"status": "uncertain", "error": "psi estimates disagree", "psi": 1.0, "p": 0.5,
            "frames_used": 50}
    row = row_from_summary("t1", summ)
    assert row["status"] == "uncertain" and row["error"] == "psi estimates disagree"
    ok = row_from_summary("t2", {"status": "ok", "psi": 1.2, "p": 0.51, "frames_used": 50})
    assert ok["status"] == "ok" and ok["error"] == ""
    stats = batch_statistics([row, ok, {"toss": "t3", "status": "error", "error": "x"}])
    assert (stats["tosses"], stats["ok"], stats["uncertain"], stats["error"]) == (3, 1, 1, 1)
    # only ok tosses enter the statistics
    assert stats["psi_n"] == 1 and stats["psi_mean"] == 1.2


def test_unresolved_face_is_uncertain():
    """No face cue (both faces painted, the heads marker hardly seen): the labelling is an
    assumption, so the toss is uncertain rather than silently ok (issue 14's close cameras)."""
    face = "face: no face cue (the painted face seen was taken as heads): may be swapped"
    st = toss_status(_est(sign_resolution={"unresolved": [face]}), 600.0)
    assert st.status == "uncertain" and "heads and tails cannot be told apart" in st.error
    tilt = "tilt: no tilt cue"
    assert toss_status(_est(sign_resolution={"unresolved": [tilt]}), 600.0).status == "ok"
    assert toss_status(_est(sign_resolution={"unresolved": [face]}), 600.0,
                       StatusConfig(face_unresolved=False)).status == "ok"
    assert "no face cue" in st.error and "contradicts" not in st.error
    # a face cue overruled by the other cues (normals/signs.py): the reason says so
    against = ("face: the labelling chosen contradicts the face cue in 9 of the 16 frames "
               "that carry it (...): the heads/tails labelling may be swapped")
    st = toss_status(_est(sign_resolution={"unresolved": [against]}), 600.0)
    assert st.status == "uncertain" and "contradicts the face cue" in st.error
    assert "no face cue" not in st.error

"""Issue 13 (combined seed 19): a stretch of the flight mirrored Z → −Z that the motion model
cannot rank below the chosen path is reported as an alternative, and the estimate's interval
carries it.

The fixture (tests/signs_mirror_case.json) is the candidate sequence of a real render of the
scenes study (ψ = 1.5333, near π/2, M̂ near the line of sight, no face cue, edge-on most of
the flight; pinhole poses at an estimated f = 580 px on an orthographic render, which bias the
two mirror candidates by ±2–6°). Its chosen path mirrors frames 21–31 and gives ψ 1.5598;
the true labelling refits to ψ 1.5393–1.5399, and which of the two fits better depends on
whose noise scale is taken as the reference.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from test_normals_synth import make_toss
from test_status import _est

from coinvision.estimate.status import toss_status
from coinvision.estimate.toss import _with_alternatives
from coinvision.normals.candidates import FrameNormals, normals_for_toss
from coinvision.normals.signs import AlternativePath, SignsConfig, resolve_signs

CASE = Path(__file__).with_name("signs_mirror_case.json")


def _case() -> tuple[list[FrameNormals], np.ndarray, float]:
    d = json.loads(CASE.read_text())
    fns = [FrameNormals(frame=f["frame"], t=f["t"], candidates=np.array(f["candidates"]),
                        allowed=np.array(f["allowed"]), se=f["se"], se_tilt=f["se_tilt"],
                        se_azimuth=f["se_azimuth"], tilt=f["tilt"], source=f["source"],
                        flags=frozenset(f["flags"]), disk_seen=f["disk_seen"])
           for f in d["frames"]]
    return fns, np.array([f["truth_normal"] for f in d["frames"]]), float(d["psi_true"])


def test_mirrored_stretch_is_reported_and_moves_psi_to_the_truth():
    fns, truth, psi_true = _case()
    sr = resolve_signs(fns)
    chosen = sr.model.psi
    # the chosen path: a stretch mirrored, ψ ≈ 0.027 off (the case this test is about)
    assert abs(chosen - psi_true) > 0.02
    assert len(sr.alternatives) >= 1
    alt = min(sr.alternatives, key=lambda a: abs(a.psi - psi_true))
    # the alternative is (nearly) the true labelling: its ψ within 0.01 of the truth, where
    # the true labelling's own fit is 0.006 off (the poses' bias); the chosen one is 0.027 off
    assert abs(alt.psi - psi_true) < 0.01
    assert alt.delta_psi == pytest.approx(alt.psi - chosen)
    assert alt.cost_margin <= 0.0 and alt.frames >= 1
    # the frames it relabels are the mirrored stretch: its labelling matches the truth there
    best = np.argmax(np.einsum("kia,ka->ki", np.stack([f.candidates for f in fns]), truth), 1)
    wrong = np.nonzero((sr.chosen != best) & (np.abs(truth[:, 2]) > 0.1))[0]
    assert len(wrong) >= 1  # frames 22 and 26 (N_Z −0.12, −0.21) mirrored
    assert sr.to_dict()["alternatives"][0]["delta_psi"] == pytest.approx(
        sr.alternatives[0].delta_psi)
    # without the search the sequence reports none (the switch works)
    assert resolve_signs(fns, config=SignsConfig(n_mirror_starts=0)).alternatives == ()


def test_interval_carries_the_alternative_and_covers_the_truth():
    fns, _, psi_true = _case()
    sr = resolve_signs(fns)
    # the chosen estimate's interval on main: [1.5412, 1.5870] around 1.5641 (not covering)
    ci = (1.5412, 1.5870)
    warnings: list[str] = []
    lo, hi = _with_alternatives(ci, sr, warnings)
    assert hi == pytest.approx(ci[1]) and lo < ci[0]
    assert lo <= psi_true <= hi
    assert any("another labelling" in w for w in warnings)
    # nothing to carry: unchanged
    none = SimpleNamespace(alternatives=())
    assert _with_alternatives(ci, none, []) == ci


def test_alternative_that_moves_psi_makes_the_toss_uncertain():
    alt = AlternativePath(psi=1.54, delta_psi=-0.02, frames=5, scale2=9.8, cost_margin=-13.0)
    st = toss_status(_est(sign_resolution={"alternatives": [alt.to_dict()]}), 600.0)
    assert st.status == "uncertain" and "sign path is ambiguous" in st.error
    # a shift below agree_tol (0.002 rad) is no doubt about ψ
    small = AlternativePath(psi=1.0, delta_psi=0.0005, frames=1, scale2=1.0, cost_margin=0.0)
    st = toss_status(_est(sign_resolution={"alternatives": [small.to_dict()]}), 600.0)
    assert st.status == "ok"


def test_clean_tosses_report_no_alternative(rng):
    """Unbiased candidates: a mirrored stretch fits far worse, so none competes (the search
    does not widen honest intervals)."""
    for psi in (0.8, 1.2, 1.5):
        meas, truth = make_toss(rng, psi=psi)
        sr = resolve_signs(normals_for_toss(meas, truth.meta))
        assert all(abs(a.delta_psi) < 0.002 for a in sr.alternatives), sr.alternatives
        assert math.isfinite(sr.model.psi)

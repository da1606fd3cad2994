"""study.json's content from toss records (coinvision.study.analysis): the blocks, and bad
input — no ok tosses, a thrower with one toss, outcomes for some tosses only."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coinvision.errors import InputError
from coinvision.ingest.metadata import TossMeta
from coinvision.study.analysis import analyse_study
from coinvision.study.faces import observed_start_face


def _rec(name, thrower, p=0.51, start="heads", landed="heads", status="ok", **kw):
    return {"toss": name, "status": status, "thrower": thrower, "psi": 1.45 if p else None,
            "p": p, "start_face": start, "landed_face": landed, **kw}


def _records(rng, throwers=("a", "b", "c"), n=10):
    out = []
    for t in throwers:
        for i in range(n):
            same = rng.random() < 0.5
            out.append(_rec(f"{t}{i}", t, p=0.5 + 0.02 * rng.random(),
                            landed="heads" if same else "tails"))
    return out


def test_blocks_present_and_json():
    study = analyse_study(_records(np.random.default_rng(0)))
    pooled = study["pooled"]
    assert set(pooled["p_predicted"]) >= {"mean", "ci95"}
    assert set(pooled["same_side_observed"]) >= {"k", "n", "rate", "ci95"}
    assert pooled["same_side_observed"]["n"] == 30
    assert [t["thrower"] for t in study["throwers"]] == ["a", "b", "c"]
    for t in study["throwers"]:
        assert t["n"] == 10 and t["p_predicted"]["ci95"] is not None
        assert t["same_side_observed"]["n"] == 10
    assert study["between_thrower_sd"]["predicted"] is not None
    assert study["between_thrower_sd"]["observed"] is not None
    assert study["test"]["n"] == 30
    assert study["references"]["bartos2023"]["ci95"] == [0.506, 0.509]
    assert study["references"]["paper2007_table1"]["median"] == 0.5027
    json.dumps(study)  # JSON-able


def test_no_ok_tosses():
    recs = [_rec(f"t{i}", "a", p=None, status="error", error="no coin") for i in range(3)]
    study = analyse_study(recs)
    assert study["pooled"]["p_predicted"] is None
    assert study["test"] is None
    assert len(study["excluded"]) == 3 and study["excluded"][0]["reason"] == "no coin"
    # the outcomes still count
    assert study["pooled"]["same_side_observed"]["n"] == 3
    assert any("no toss has a predicted p" in n for n in study["notes"])
    assert analyse_study([])["tosses"]["total"] == 0


def test_thrower_with_one_toss():
    recs = _records(np.random.default_rng(1), throwers=("a", "b"), n=6)
    recs.append(_rec("solo", "z", p=0.53))
    study = analyse_study(recs)
    z = next(t for t in study["throwers"] if t["thrower"] == "z")
    assert z["n"] == 1 and z["p_predicted"]["ci95"] is None
    assert z["p_predicted"]["mean"] == 0.53
    assert study["pooled"]["p_predicted"]["n"] == 13  # pooled with the others
    assert any("thrower z: one toss" in n for n in study["notes"])


def test_outcomes_for_some_tosses_only():
    recs = _records(np.random.default_rng(2))
    for r in recs[::3]:
        r["landed_face"] = None
    study = analyse_study(recs)
    assert study["tosses"]["with_outcome"] == 20
    assert study["pooled"]["same_side_observed"]["n"] == 20
    assert study["pooled"]["p_predicted"]["n"] == 30
    assert study["test"]["n"] == 20
    assert any("outcomes recorded for 20 of 30" in n for n in study["notes"])


def test_start_face_from_footage_and_unknown_thrower():
    recs = [_rec("x", None, start=None, landed="tails", start_face_observed="tails"),
            _rec("y", "", start=None, landed="tails"),
            _rec("w", "q", start="heads", landed="heads", start_face_observed="tails")]
    study = analyse_study(recs)
    rows = {r["toss"]: r for r in study["per_toss"]}
    assert rows["x"]["same_side"] == 1.0 and rows["x"]["thrower"] == "(unknown)"
    assert rows["y"]["same_side"] is None
    notes = " ".join(study["notes"])
    assert "read from the footage" in notes and "no start face" in notes
    assert "disagrees" in notes and "without a thrower" in notes


@pytest.mark.parametrize("field,value", [("start_face", "up"), ("landed_face", 1),
                                         ("thrower", ["a"]), ("session", True)])
def test_toss_json_study_fields_invalid(field, value):
    with pytest.raises(InputError, match=rf"^x/toss.json: {field} must be"):
        TossMeta.from_dict({field: value}, source="x/toss.json")


def test_toss_json_study_fields_valid():
    m = TossMeta.from_dict({"thrower": 7, "session": "am", "start_face": "Heads",
                            "landed_face": "tails"})
    assert (m.thrower, m.session, m.start_face, m.landed_face) == ("7", "am", "heads", "tails")
    assert m.to_dict()["start_face"] == "heads"
    assert "thrower" not in TossMeta().to_dict()  # written only when recorded


def test_observed_start_face_rules():
    frames = np.arange(5)
    t = frames / 600
    n = np.array([[0, 0.9, 0.436], [0, 0.8, 0.6], [0, -0.2, 0.98], [0, -0.9, 0.436],
                  [0, -1, 0]], dtype=float)
    used = np.array([False, True, True, True, True])
    up = (0.0, 1.0, 0.0)
    r = observed_start_face(frames, t, n, used, up)
    assert r["start_face_observed"] == "heads" and r["start_face_observed_frame"] == 1
    r = observed_start_face(frames, t, n, used, up, release_t=2.5 / 600)
    assert r["start_face_observed"] == "tails" and r["start_face_observed_frame"] == 3
    r = observed_start_face(frames, t, n, used, up, unresolved=["tilt: no tilt cue ..."])
    assert r["start_face_observed"] is None and "tilt" in r["start_face_observed_note"]
    n2 = n.copy()
    n2[1] = [1, 0.01, 0]
    r = observed_start_face(frames, t, n2, used, up)
    assert r["start_face_observed"] is None and "edge-on" in r["start_face_observed_note"]


def test_start_face_disagreement_is_a_warning():
    from types import SimpleNamespace

    from coinvision.study.faces import start_face_fields

    est = SimpleNamespace(frames=np.array([0, 1, 2]), used=np.array([True, True, True]),
                          normals=np.array([[0, -0.9, 0.436]] * 3), up=(0.0, 1.0, 0.0))
    times = {0: 0.0, 1: 1 / 600, 2: 2 / 600}
    fields, warnings = start_face_fields({"sign_resolution": {"unresolved": []}}, est, times,
                                         "heads")
    assert fields["start_face_observed"] == "tails"
    assert len(warnings) == 1 and warnings[0].startswith(
        "start_face: toss.json says heads, the footage shows tails up from frame 0")
    assert start_face_fields({}, est, times, "tails")[1] == []
    assert start_face_fields({}, None, times, "tails")[0]["start_face_observed"] is None

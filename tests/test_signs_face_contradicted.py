"""The heads/tails labelling is stated only where the face cue decides it: where the sign
resolution overrules the face cue in at least half of the frames that carry it (their cue
lost to the other frames' continuity and tilt cues), the labelling is unresolved
(``face:`` in ``unresolved``; summary.json ``face_labels`` = ``unknown``)."""

from __future__ import annotations

import importlib
from types import SimpleNamespace

import numpy as np
import pytest

from coinvision.normals.signs import _face_contradicted


def test_face_contradicted_counts_frames_against_their_cue():
    fns = [SimpleNamespace(face_sign=s) for s in (1, 1, -1, 0, 1, -1)]
    nz = np.array([0.3, -0.2, -0.5, 0.4, -0.1, 0.6])    # chosen normals' N_Z
    normals = np.column_stack((np.zeros(6), np.sqrt(1 - nz ** 2), nz))
    # cue +1 needs N_Z > 0, −1 needs N_Z < 0; frame 3 has no cue
    assert _face_contradicted(fns, np.arange(6), normals) == (3, 5)
    assert _face_contradicted(fns, np.array([0, 2, 3]), normals[[0, 2, 3]]) == (0, 2)
    edge_on = normals.copy()
    edge_on[:, 2] = 0.0                                   # exactly edge-on: no side to read
    assert _face_contradicted(fns, np.arange(6), edge_on) == (0, 0)


@pytest.mark.slow
def test_rolling_seed1_unread_shutter_states_no_labelling(tmp_path):
    """The lens study's rolling-shutter seed 1 analysed without its readout (sheared
    outlines): the marker, seen in 3 frames, says heads, and the sign resolution chose −N in
    all three (main: ``face_labels`` ``known`` with all 16 used frames' normals > 90° from
    the truth's). The labelling is now not stated."""
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline import analyse_toss, face_labels
    from coinvision.pipeline_config import load_pipeline
    from coinvision.synth.footage import toss_meta, write_toss
    from coinvision.synth.render import render_toss

    lens = importlib.import_module("pipelines.studies.lens")
    frames, truth = render_toss(*lens.rolling(1)[""], seed=1)
    meta = lens._metas("rolling", toss_meta(truth))["none"]
    d = tmp_path / "rolling001_none"
    write_toss(d, frames, truth, meta)
    a = analyse_toss(open_toss(d), load_pipeline("default"))
    unresolved = a.estimate.sign_resolution["unresolved"]
    assert any(u.startswith("face: the labelling chosen contradicts") for u in unresolved)
    assert face_labels(a) == "unknown" and a.status == "uncertain"

"""Shared, seeded fixtures."""

from __future__ import annotations

import logging
import os

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator: every test that draws numbers is repeatable.

    The seed is 20070101 unless the environment variable ``COINVISION_TEST_SEED`` sets
    another (an integer): sweeps over seeds check that a statistical test does not pass at
    one seed only.
    """
    return np.random.default_rng(int(os.environ.get("COINVISION_TEST_SEED", "20070101")))


@pytest.fixture(autouse=True)
def _restore_logging():
    """The CLI configures the root logger (its level, e.g. ERROR for -q); undo that after
    each test so that later tests see the default logging set-up."""
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    yield
    root.setLevel(level)
    for h in list(root.handlers):
        if h not in handlers:
            root.removeHandler(h)
    for h in handlers:
        if h not in root.handlers:
            root.addHandler(h)
    logging.captureWarnings(False)


@pytest.fixture(scope="session")
def close_seed4(tmp_path_factory):
    """The lens study's close camera, seed 4 (``lens.py close``; f not given), rendered once
    for the tests that analyse it (≈ 5–10 s a render): ``(toss directory, truth)``."""
    import importlib

    from coinvision.synth.footage import toss_meta, write_toss
    from coinvision.synth.render import render_toss

    lens = importlib.import_module("pipelines.studies.lens")
    frames, truth = render_toss(*lens.close(4)[""], seed=4)
    d = tmp_path_factory.mktemp("lens") / "close004"
    write_toss(d, frames, truth, lens._metas("close", toss_meta(truth))["estimated"])
    return d, truth

"""Monte-Carlo accuracy of the ellipse fits (issue 2 acceptance; docs/conventions.md §6 anchors).

σ = 0.5 px isotropic noise on 300 points uniformly spread in the parametric angle, a = 50 px,
random centre and angle; seeded. Cases: full ring b/a = 0.5, ring b/a = 0.08 (near edge-on),
half arc of a b/a = 0.5 ellipse (parametric angles [0, π]: from one major vertex through a
minor vertex to the other). The refined fit and the direct fit are run on 200 trials per case;
the (slow) maximum-likelihood reference on the first 40 of them, compared on the same trials.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse, fit_ellipse, fit_ellipse_direct, fit_ellipse_ml

A_PX = 50.0
SIGMA = 0.5
N_POINTS = 300
N_TRIALS = 200
N_ML = 40
CASES = {"ring_0.5": (0.5, 0.0, 2 * math.pi), "ring_0.08": (0.08, 0.0, 2 * math.pi),
         "half_arc_0.5": (0.5, 0.0, math.pi)}


@cache
def _trials(case: str) -> dict[str, np.ndarray]:
    ratio, t0, t1 = CASES[case]
    rng = np.random.default_rng([20070101, list(CASES).index(case)])
    out: dict[str, list] = {"direct": [], "refined": [], "ml": [], "theta_err": [],
                            "se_ratio": [], "se_theta": [], "truth": []}
    for k in range(N_TRIALS):
        e = Ellipse(*rng.uniform(100.0, 400.0, 2), A_PX, A_PX * ratio, rng.uniform(0, math.pi))
        pts = e.points(t=rng.uniform(t0, t1, N_POINTS)) + rng.normal(0.0, SIGMA, (N_POINTS, 2))
        d, r = fit_ellipse_direct(pts), fit_ellipse(pts)
        assert d and r and r.method == "refined", (d, r)
        out["direct"].append(d.ellipse.axis_ratio - ratio)
        out["refined"].append(r.ellipse.axis_ratio - ratio)
        dth = (r.ellipse.theta - e.theta + math.pi / 2) % math.pi - math.pi / 2
        out["theta_err"].append(dth)
        out["se_ratio"].append(r.se_axis_ratio)
        out["se_theta"].append(r.se_theta)
        if k < N_ML:
            m = fit_ellipse_ml(pts)
            assert m, m
            out["ml"].append(m.ellipse.axis_ratio - ratio)
    return {k: np.asarray(v) for k, v in out.items()}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.mark.parametrize("case", ["ring_0.08", "half_arc_0.5"])
def test_refined_attains_ml_and_beats_direct(case: str) -> None:
    tr = _trials(case)
    refined, direct = _rms(tr["refined"]), _rms(tr["direct"])
    assert refined * 2.0 <= direct, (refined, direct)
    ml, refined_same = _rms(tr["ml"]), _rms(tr["refined"][:N_ML])
    assert refined_same <= 1.15 * ml, (refined_same, ml)


def test_full_ring_no_worse_than_direct() -> None:
    tr = _trials("ring_0.5")
    assert _rms(tr["refined"]) <= _rms(tr["direct"])
    assert _rms(tr["refined"][:N_ML]) <= 1.15 * _rms(tr["ml"])


def test_covariance_predicts_monte_carlo_spread() -> None:
    tr = _trials("ring_0.5")
    for err, se in ((tr["refined"], tr["se_ratio"]), (tr["theta_err"], tr["se_theta"])):
        spread = float(np.std(err))
        predicted = float(np.sqrt(np.mean(np.square(se))))
        assert abs(predicted / spread - 1.0) < 0.25, (predicted, spread)

"""The fast paths of the sign resolution: Viterbi variants, memoised starts, consistency."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from test_normals_synth import make_toss

from coinvision.normals.candidates import NormalsConfig, normals_for_toss
from coinvision.normals.signs import (
    _batch_costs,
    _best_of_batch,
    _uniform_grid_trig,
    _viterbi,
    resolve_signs,
)


def _brute(unary, pair):
    m, s = unary.shape
    return min(itertools.product(range(s), repeat=m),
               key=lambda p: (sum(unary[k, p[k]] for k in range(m))
                              + sum(pair[k, p[k], p[k + 1]] for k in range(m - 1))))


@pytest.mark.parametrize("ties", [False, True])
def test_batched_viterbi_equals_one_path_runs_and_brute_force(rng, ties):
    """G paths at once (numpy) = each path alone (Python floats) = brute force; with integer
    costs (many exact ties) both break them the same way."""
    for _ in range(10):
        g, m = int(rng.integers(2, 5)), int(rng.integers(1, 6))
        unary = rng.random((g, m, 4))
        pair = rng.random((g, m - 1, 4, 4))
        if ties:
            unary, pair = np.floor(3 * unary), np.floor(3 * pair)
        paths, costs = _viterbi(unary, pair)
        for q in range(g):
            p1, c1 = _viterbi(unary[q:q + 1], pair[q:q + 1])
            assert np.array_equal(paths[q], p1[0])
            assert costs[q] == c1[0]
            best = _brute(unary[q], pair[q])
            ref = (sum(unary[q, k, best[k]] for k in range(m))
                   + sum(pair[q, k, best[k], best[k + 1]] for k in range(m - 1)))
            assert costs[q] == pytest.approx(ref, abs=1e-12)
            if not ties:
                assert tuple(paths[q]) == best


def test_viterbi_with_infinite_costs(rng):
    """A forbidden state (inf) is avoided; the single-path call falls back to numpy."""
    unary = rng.random((1, 6, 4))
    unary[0, :, 0] = np.inf
    pair = rng.random((1, 5, 4, 4))
    path, cost = _viterbi(unary, pair)
    assert np.all(path[0] != 0) and math.isfinite(cost[0])
    many, costs = _viterbi(np.repeat(unary, 2, axis=0), np.repeat(pair, 2, axis=0))
    assert np.array_equal(many[0], path[0]) and costs[0] == cost[0]


def test_the_model_follows_the_chosen_normals_whichever_copy_wins(rng):
    """Without a face cue the continuity costs and the model's tangent-plane residuals cannot
    tell a candidate from its antipode, so which copy the search lands on is a tie (and
    segments of both can mix). Reversing every frame's candidate order (i → 3 − i is N → −N)
    changes how the ties fall. Either way every kept normal must lie on the model's side
    (N·N_model > 0), and the model must be the fit of the kept normals."""
    cfg = NormalsConfig(face_cue=False)
    for _ in range(3):
        meas, truth = make_toss(rng)
        fns = normals_for_toss(meas, truth.meta, config=cfg)
        rev = [replace(f, candidates=f.candidates[::-1].copy(), allowed=f.allowed[::-1].copy())
               for f in fns]
        for sr in (resolve_signs(fns), resolve_signs(rev)):
            k = sr.kept
            dots = np.sum(sr.model.predict(sr.t[k]) * sr.normals[k], axis=1)
            assert np.all(dots > 0)
            assert sr.counts["kept"] == int(k.sum()) >= 0.5 * sr.counts["with_candidates"]


def test_resolution_is_deterministic(rng):
    meas, truth = make_toss(rng)
    fns = normals_for_toss(meas, truth.meta)
    a, b = resolve_signs(fns), resolve_signs(fns)
    assert np.array_equal(a.chosen, b.chosen) and np.array_equal(a.kept, b.kept)
    assert a.model.psi == b.model.psi and a.model.omega == b.model.omega


@pytest.mark.parametrize("m", [1, 2, 5, 40])
def test_best_of_batch_is_the_batched_argmin_and_its_path(rng, m):
    """The costs-only forward pass picks the same member (first minimum, ties included) and
    the same path as the full batched Viterbi."""
    for ties in (False, True):
        g = 12
        unary = rng.random((m, 4)) * (rng.random((m, 4)) < 0.5) * 1000
        pair = np.minimum(rng.random((g, m - 1, 4, 4)) * 30, 25)
        if ties:
            unary, pair = np.floor(unary), np.floor(pair / 10)
        paths, costs = _viterbi(np.repeat(unary[None], g, axis=0), pair)
        assert np.array_equal(_batch_costs(unary, pair), costs)
        q, path = _best_of_batch(unary, pair)
        assert q == int(np.argmin(costs))
        assert np.array_equal(path, paths[q])


def test_uniform_grid_trig_matches_direct(rng):
    tc = rng.uniform(-0.1, 0.1, 120)
    grid = np.arange(2 * math.pi * 5, 2 * math.pi * 120, 2 * math.pi / 1.5)
    c, s = _uniform_grid_trig(grid, tc)
    np.testing.assert_allclose(c, np.cos(grid[:, None] * tc), rtol=0, atol=1e-12)
    np.testing.assert_allclose(s, np.sin(grid[:, None] * tc), rtol=0, atol=1e-12)
    uneven = np.sort(rng.uniform(30, 700, 40))
    c, s = _uniform_grid_trig(uneven, tc)
    assert np.array_equal(c, np.cos(uneven[:, None] * tc))


def test_unrolled_four_state_path_equals_the_generic_one(rng):
    from coinvision.normals.signs import _viterbi_one

    for ties in (False, True):
        unary = rng.random((30, 5))
        pair = rng.random((29, 5, 5))
        if ties:
            unary, pair = np.floor(2 * unary), np.floor(2 * pair)
        generic = _viterbi_one(unary.tolist(), pair.tolist(), 5)  # s = 5: the generic loop
        assert generic[1] == pytest.approx(_brute_cost(unary, pair, generic[0]))
        four = _viterbi_one(unary[:, :4].tolist(), pair[:, :4, :4].tolist(), 4)  # unrolled
        assert four[0] == list(_viterbi_np(unary[:, :4], pair[:, :4, :4]))
        assert four[1] == pytest.approx(_brute_cost(unary[:, :4], pair[:, :4, :4], four[0]))


def _brute_cost(unary, pair, path):
    return (sum(unary[k, path[k]] for k in range(len(path)))
            + sum(pair[k, path[k], path[k + 1]] for k in range(len(path) - 1)))


def _viterbi_np(unary, pair):
    """The batched numpy path for one problem (two identical copies force it)."""
    paths, _ = _viterbi(np.stack([unary, unary]), np.stack([pair, pair]))
    return paths[0]

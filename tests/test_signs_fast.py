"""The compiled kernels of the sign resolution (Viterbi, the greedy rule) against independent
references (brute-force enumeration, the rule written out with numpy); memoised starts."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from test_normals_synth import make_toss

from coinvision.normals.candidates import NormalsConfig, normals_for_toss
from coinvision.normals.signs import (
    _best_of_batch,
    _uniform_grid_trig,
    _viterbi,
    resolve_signs,
)


def _brute(unary, pair):
    """The min-cost path by enumerating all S^m paths, and its cost."""
    m, s = unary.shape

    def cost(p):
        return (sum(unary[k, p[k]] for k in range(m))
                + sum(pair[k, p[k], p[k + 1]] for k in range(m - 1)))

    best = min(itertools.product(range(s), repeat=m), key=cost)
    return best, cost(best)


def _path_cost(unary, pair, path):
    return (sum(unary[k, path[k]] for k in range(len(path)))
            + sum(pair[k, path[k], path[k + 1]] for k in range(len(path) - 1)))


@pytest.mark.parametrize("ties", [False, True])
@pytest.mark.parametrize("s", [2, 4, 5])
def test_viterbi_batch_equals_brute_force(rng, ties, s):
    """Every problem of a batch gets the min-cost path of a brute-force enumeration; with
    integer costs (many exact ties) its path still costs the minimum. Costs are sums of a few
    floats in another order than the enumeration's: equal to 1e-12."""
    for _ in range(8):
        g, m = int(rng.integers(1, 5)), int(rng.integers(1, 6))
        unary = rng.random((g, m, s))
        pair = rng.random((g, m - 1, s, s))
        if ties:
            unary, pair = np.floor(3 * unary), np.floor(3 * pair)
        paths, costs = _viterbi(unary, pair)
        assert paths.shape == (g, m) and costs.shape == (g,)
        for q in range(g):
            best, ref = _brute(unary[q], pair[q])
            assert costs[q] == pytest.approx(ref, abs=1e-12)
            assert _path_cost(unary[q], pair[q], paths[q]) == pytest.approx(ref, abs=1e-12)
            if not ties:
                assert tuple(paths[q]) == best
        # a shared unary (G_u = 1) is the same as G copies of it
        shared, c_shared = _viterbi(unary[:1], pair)
        rep, c_rep = _viterbi(np.repeat(unary[:1], g, axis=0), pair)
        assert np.array_equal(shared, rep) and np.array_equal(c_shared, c_rep)


def test_viterbi_ties_go_to_the_lowest_state():
    """All costs equal: every path is optimal, the lowest state (0) is taken throughout."""
    paths, costs = _viterbi(np.ones((2, 5, 4)), np.zeros((2, 4, 4, 4)))
    assert np.array_equal(paths, np.zeros((2, 5), dtype=np.int64))
    assert np.array_equal(costs, [5.0, 5.0])


def test_viterbi_with_infinite_costs(rng):
    """A forbidden state (inf) is avoided, alone and in a batch."""
    unary = rng.random((1, 6, 4))
    unary[0, :, 0] = np.inf
    pair = rng.random((1, 5, 4, 4))
    path, cost = _viterbi(unary, pair)
    assert np.all(path[0] != 0) and math.isfinite(cost[0])
    assert tuple(path[0]) == _brute(unary[0], pair[0])[0]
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


@pytest.mark.parametrize("m", [1, 2, 5])
def test_best_of_batch_is_the_brute_force_argmin(rng, m):
    """The member with the least brute-force min cost (the first, on ties), and its path."""
    for ties in (False, True):
        g = 6
        unary = rng.random((m, 4)) * (rng.random((m, 4)) < 0.5) * 1000
        pair = np.minimum(rng.random((g, m - 1, 4, 4)) * 30, 25)
        if ties:
            unary, pair = np.floor(unary), np.floor(pair / 10)
        refs = [_brute(unary, pair[q]) for q in range(g)]
        q, path = _best_of_batch(unary, pair)
        least = min(c for _, c in refs)
        assert refs[q][1] == pytest.approx(least, abs=1e-9)
        assert all(c > least + 1e-9 for _, c in refs[:q])        # the first of the least
        assert _path_cost(unary, pair[q], path) == pytest.approx(least, abs=1e-9)


def _greedy_reference(cands, allowed, weight):
    """The paper's greedy rule, written out directly with numpy (one frame at a time)."""
    m = len(cands)
    idx = np.zeros(m, dtype=np.int64)
    idx[0] = int(np.argmax(allowed[0]))
    dots, prev_turn = [], None
    for k in range(1, m):
        prev = cands[k - 1, idx[k - 1]]
        options = np.nonzero(allowed[k])[0]
        d = cands[k, options] @ prev
        if not dots:
            j = options[int(np.argmax(d))]
        else:
            cost = np.abs(d - np.median(dots))
            turns = np.zeros(len(options))
            if k >= 2:
                step0 = prev - cands[k - 2, idx[k - 2]]
                step0 -= (step0 @ prev) * prev
                for q, o in enumerate(options):
                    step1 = cands[k, o] - prev
                    step1 -= (step1 @ prev) * prev
                    turns[q] = math.atan2(float(np.cross(step0, step1) @ prev),
                                          float(step0 @ step1))
                if prev_turn is not None:
                    cost = cost + weight * np.abs(turns - prev_turn) / math.pi
            q = int(np.argmin(cost))
            j = options[q]
            if k >= 2:
                prev_turn = float(turns[q])
        dots.append(float(cands[k, j] @ prev))
        idx[k] = j
    return idx


def test_greedy_path_equals_the_direct_rule(rng):
    from coinvision.normals.signs import SignsConfig, _paper2007

    for face in (True, False):
        meas, truth = make_toss(rng)
        fns = [f for f in normals_for_toss(meas, truth.meta,
                                            config=NormalsConfig(face_cue=face))
               if f.has_candidates]
        cands = np.stack([f.candidates for f in fns])
        allowed = np.stack([f.allowed for f in fns])
        t = np.array([f.t for f in fns])
        got = _paper2007(cands, allowed, t, SignsConfig())
        assert np.array_equal(got, _greedy_reference(cands, allowed, 0.5))


def test_uniform_grid_trig_matches_direct(rng):
    tc = rng.uniform(-0.1, 0.1, 120)
    grid = np.arange(2 * math.pi * 5, 2 * math.pi * 120, 2 * math.pi / 1.5)
    c, s = _uniform_grid_trig(grid, tc)
    np.testing.assert_allclose(c, np.cos(grid[:, None] * tc), rtol=0, atol=1e-12)
    np.testing.assert_allclose(s, np.sin(grid[:, None] * tc), rtol=0, atol=1e-12)
    uneven = np.sort(rng.uniform(30, 700, 40))
    c, s = _uniform_grid_trig(uneven, tc)
    assert np.array_equal(c, np.cos(uneven[:, None] * tc))

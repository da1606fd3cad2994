"""Tolerances that follow from a comparison's problem, not from one machine's printout.

Three kinds of comparison recur in the tests:

- the same quantity by two routes that differ only in rounding (a batched path and its loop, a
  closed form and LAPACK): they agree to a small multiple of ε · condition number · magnitude
  (:func:`rounding`);
- two converged optimisers of the same objective (the project's fit and scipy's): each stops
  within a fraction of a standard error of the minimum, set by its stopping rule, so they agree
  to that fraction of the parameters' standard errors (:func:`assert_within_se`), and, being at
  one minimum, their costs agree to second order in that distance;
- a Newton iteration stopped after a last step δ: its error is ≈ K·δ² (quadratic convergence).

Each test still states, in a one-line comment, why its numbers are what they are.
"""

from __future__ import annotations

import numpy as np

EPS = float(np.finfo(float).eps)


def rounding(magnitude: float | np.ndarray, *, cond: float = 1.0, k: float = 64.0
             ) -> float | np.ndarray:
    """A rounding-level tolerance: ``k · ε · cond · magnitude``.

    ``magnitude`` is the size of the values compared (or of the terms that cancel into them),
    ``cond`` the condition number of the computation, ``k`` the number of operations' worth
    of slack (64 by default: a few dozen roundings that need not cancel).
    """
    return k * EPS * cond * np.asarray(magnitude, float)


def assert_within_se(got: np.ndarray, ref: np.ndarray, se: np.ndarray, frac: float, *,
                     what: str = "") -> None:
    """Assert |got − ref| ≤ frac · se element-wise (two optimisers' results, in standard
    errors of the parameters); the message gives the differences in units of se."""
    got, ref, se = (np.asarray(v, float) for v in (got, ref, se))
    d = np.abs(got - ref) / se
    assert np.all(d <= frac), f"{what}: |Δ|/se = {d} > {frac}"

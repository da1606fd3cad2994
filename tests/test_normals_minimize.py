"""minimize_bounded: scipy's bounded Brent method without scipy, the same floats."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from coinvision.normals.minimize import minimize_bounded

FUNCS = {
    "quadratic": lambda x: (x - 0.3) ** 2,
    "cosine": lambda x: math.cos(3.0 * x) + 0.1 * x,
    "abs_kink": lambda x: abs(x - 1.234567),
    "flat": lambda x: 1.0,
    "monotone": lambda x: math.exp(x),
    "narrow": lambda x: -1.0 / (1e-4 + (x - 2.5) ** 2),
}


@pytest.mark.parametrize("name", sorted(FUNCS))
@pytest.mark.parametrize(("lo", "hi", "xatol"), [(-2.0, 3.0, 1e-5), (0.0, 4.0, 1e-9),
                                                  (2.4, 2.6, 1e-4), (-1e3, 1e3, 1e-3),
                                                  (1.0, 1.0, 1e-5)])
def test_same_as_scipy(name: str, lo: float, hi: float, xatol: float) -> None:
    f = FUNCS[name]
    calls: list[float] = []

    def g(x: float) -> float:
        calls.append(float(x))
        return f(float(x))

    ref = minimize_scalar(g, bounds=(lo, hi), method="bounded", options={"xatol": xatol})
    ref_calls, calls[:] = list(calls), []
    x, fx, n = minimize_bounded(g, lo, hi, xatol=xatol)
    assert calls == ref_calls  # the same trial points, bitwise
    assert (x, fx, n) == (float(ref.x), float(ref.fun), int(ref.nfev))


def test_random_polynomials(rng: np.random.Generator) -> None:
    for _ in range(50):
        c = rng.normal(size=5)
        lo, hi = sorted(rng.uniform(-3, 3, 2))

        def f(x: float, c: np.ndarray = c) -> float:
            return float(np.polyval(c, x))

        ref = minimize_scalar(f, bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-6})
        x, fx, _ = minimize_bounded(f, lo, hi, xatol=1e-6)
        assert x == float(ref.x) and fx == float(ref.fun)


def test_convex_minimum_by_brute_force(rng: np.random.Generator) -> None:
    for _ in range(20):
        x0, s = rng.uniform(-2, 2), rng.uniform(0.1, 5)
        x, _, _ = minimize_bounded(lambda v, s=s, x0=x0: s * math.cosh(v - x0), -1.0, 1.5,
                                   xatol=1e-8)
        grid = np.linspace(-1.0, 1.5, 25001)
        brute = float(grid[np.argmin(s * np.cosh(grid - x0))])
        assert abs(x - brute) <= 2e-4


def test_maxiter_and_bad_bounds() -> None:
    x, _, n = minimize_bounded(lambda v: (v - 0.1) ** 2, 0.0, 1.0, xatol=1e-12, maxiter=4)
    ref = minimize_scalar(lambda v: (v - 0.1) ** 2, bounds=(0.0, 1.0), method="bounded",
                          options={"xatol": 1e-12, "maxiter": 4})
    assert n == 4 and x == float(ref.x)
    with pytest.raises(ValueError):
        minimize_bounded(lambda v: v, 1.0, 0.0)
    with pytest.raises(ValueError):
        minimize_bounded(lambda v: v, 0.0, math.inf)

"""A bounded scalar minimiser without scipy: Brent's method as ``minimize_scalar(bounded)``.

:func:`minimize_bounded` is scipy.optimize's ``_minimize_scalar_bounded`` (Brent's
golden-section search with parabolic interpolation, Forsythe–Malcolm–Moler's ``fmin``) on
Python floats: the same steps, comparisons and stopping rule, so the same trial points and the
same minimiser, bitwise. It exists so that the modules the pipeline imports need not import
scipy.optimize (about 0.4 s of start-up in every batch worker).
"""

from __future__ import annotations

import math
from collections.abc import Callable

__all__ = ["minimize_bounded"]

_SQRT_EPS = math.sqrt(2.2e-16)
_GOLDEN = 0.5 * (3.0 - math.sqrt(5.0))


def _sign(x: float) -> float:
    """numpy.sign of a float (0 for 0, NaN for NaN)."""
    if x > 0:
        return 1.0
    if x < 0:
        return -1.0
    return 0.0 if x == 0 else math.nan


def minimize_bounded(func: Callable[[float], float], lo: float, hi: float, *,
                     xatol: float = 1e-5, maxiter: int = 500) -> tuple[float, float, int]:
    """Minimise ``func`` on [lo, hi] by Brent's bounded method.

    Parameters
    ----------
    func : callable
        float → float.
    lo, hi : float
        Finite bounds, lo ≤ hi.
    xatol : float, keyword-only
        Absolute tolerance on the minimiser.
    maxiter : int, keyword-only
        Most function evaluations.

    Returns
    -------
    (x, f(x), n_evaluations)
        As scipy ``minimize_scalar(func, bounds=(lo, hi), method="bounded",
        options={"xatol": xatol, "maxiter": maxiter})``'s ``x``, ``fun``, ``nfev``.

    Raises
    ------
    ValueError
        Non-finite bounds or lo > hi.
    """
    a, b = float(lo), float(hi)
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError("Optimization bounds must be finite scalars.")
    if a > b:
        raise ValueError("The lower bound exceeds the upper bound.")
    fulc = a + _GOLDEN * (b - a)
    nfc, xf = fulc, fulc
    rat = e = 0.0
    x = xf
    fx = float(func(x))
    num = 1
    ffulc = fnfc = fx
    xm = 0.5 * (a + b)
    tol1 = _SQRT_EPS * abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while abs(xf - xm) > (tol2 - 0.5 * (b - a)):
        golden = True
        if abs(e) > tol1:  # parabolic fit
            golden = False
            r = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            r = e
            e = rat
            if abs(p) < abs(0.5 * q * r) and p > q * (a - xf) and p < q * (b - xf):
                rat = (p + 0.0) / q
                x = xf + rat
                if (x - a) < tol2 or (b - x) < tol2:
                    rat = tol1 * (_sign(xm - xf) + (1.0 if xm - xf == 0 else 0.0))
            else:
                golden = True
        if golden:
            e = (a - xf) if xf >= xm else (b - xf)
            rat = _GOLDEN * e
        si = _sign(rat) + (1.0 if rat == 0 else 0.0)
        x = xf + si * max(abs(rat), tol1)
        fu = float(func(x))
        num += 1
        if fu <= fx:
            if x >= xf:
                a = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = x, fu
        else:
            if x < xf:
                a = x
            else:
                b = x
            if fu <= fnfc or nfc == xf:
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = x, fu
            elif fu <= ffulc or fulc == xf or fulc == nfc:
                fulc, ffulc = x, fu
        xm = 0.5 * (a + b)
        tol1 = _SQRT_EPS * abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if num >= maxiter:
            break
    return xf, fx, num

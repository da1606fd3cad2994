"""Whether the hand-written stand-ins for scipy / pandas still pay, measured in one run.

Usage::

    python benchmarks/bench_standins.py [--toss DIR] [--repeat R]

The stand-ins exist to keep scipy and pandas out of processes that otherwise never import
them. Prints, each the best of R:

1. **What each run imports**: the heavy modules (scipy, pandas) in ``sys.modules`` after a
   ``coinvision report TOSS --no-plots`` (default data/toss27) and its wall time.
2. **Import cost** (``python -X importtime``, cumulative, ms) of scipy.optimize (for
   :mod:`coinvision.normals.minimize` and the Levenberg–Marquardt of
   :mod:`coinvision.normals.model`), pandas (frames.csv's writer) after what the single-toss
   run already imports (numpy, numba, cv2, coinvision.pipeline), and of scipy.special
   (the t table of :mod:`coinvision.batch._t975`) in a bare interpreter, as a fully
   resumed batch is (it imports no numpy).
3. **Run time** of each stand-in against the scipy function it replaces, on the pipeline's
   own problems (a synthetic toss of tests/test_normals_synth.make_toss): Brent on the
   ω periodogram's residual (:func:`coinvision.normals.signs._omega_rss`) against
   ``scipy.optimize.minimize_scalar(method="bounded")`` (and whether the minimisers agree
   bitwise), and :func:`coinvision.normals.model.fit_precession` against
   ``scipy.optimize.least_squares`` (trf, the same box, loss, scale and analytic Jacobian),
   with the difference in ψ.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

PRELUDE = "import numpy, numba, cv2, coinvision.pipeline"


def _import_ms(module: str, prelude: str, repeat: int) -> float:
    """Best-of-``repeat`` cumulative import time of ``module`` after ``prelude``, ms."""
    best = math.inf
    for _ in range(repeat):
        code = f"{prelude}\nimport {module}" if prelude else f"import {module}"
        proc = subprocess.run([sys.executable, "-X", "importtime", "-c", code], cwd=ROOT,
                              capture_output=True, text=True, check=True)
        for line in proc.stderr.splitlines():
            m = re.match(r"import time:\s+\d+ \|\s+(\d+) \| (\S+)$", line)
            if m and m.group(2) == module:
                best = min(best, int(m.group(1)) / 1e3)
    return best


def _toss_run(toss: Path, repeat: int) -> tuple[float, list[str]]:
    """Best wall time of ``coinvision report TOSS --no-plots`` in a fresh process, and the
    heavy modules it imported."""
    script = ("import json, sys, tempfile\n"
              "from coinvision.cli import main\n"
              "out = tempfile.mkdtemp()\n"
              f"code = main(['report', {str(toss)!r}, '--no-plots', '-q', '--out', out])\n"
              "print(json.dumps(sorted(m for m in ('scipy', 'scipy.optimize', 'scipy.special',"
              " 'scipy.stats', 'pandas', 'matplotlib') if m in sys.modules)))\n")
    best, heavy = math.inf, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                              text=True, check=True)
        best = min(best, time.perf_counter() - t0)
        heavy = json.loads(proc.stdout.strip().splitlines()[-1])
    return best, heavy


def _best(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _runtime(repeat: int) -> None:
    from scipy.optimize import least_squares, minimize_scalar
    from test_normals_synth import make_toss

    from coinvision.normals import model as model_mod
    from coinvision.normals import signs as signs_mod
    from coinvision.normals.candidates import normals_for_toss
    from coinvision.normals.minimize import minimize_bounded

    rng = np.random.default_rng(15)
    meas, truth = make_toss(rng)
    fns = [f for f in normals_for_toss(meas, truth.meta) if f.has_candidates]
    cands = np.stack([f.candidates for f in fns])
    t = np.array([f.t for f in fns])
    se = np.array([f.se for f in fns])
    n0 = cands[:, 0]
    feats = np.column_stack([n0[:, 0] ** 2 - n0[:, 1] ** 2, 2 * n0[:, 0] * n0[:, 1],
                             n0[:, 2] ** 2])
    w = 1.0 / (se ** 2 + 0.01 ** 2)
    tc = t - t.mean()
    zk = np.zeros(len(t), bool)
    om = truth.omega_n

    def rss(o: float) -> float:
        return float(signs_mod._omega_rss(np.array([o]), tc, feats, w, zk, zk * 0.0)[0])

    lo, hi, xatol = 0.97 * om, 1.03 * om, 1e-4 * om
    mine = minimize_bounded(rss, lo, hi, xatol=xatol)
    ref = minimize_scalar(rss, bounds=(lo, hi), method="bounded", options={"xatol": xatol})
    t_mine = _best(lambda: minimize_bounded(rss, lo, hi, xatol=xatol), repeat)
    t_ref = _best(lambda: minimize_scalar(rss, bounds=(lo, hi), method="bounded",
                                          options={"xatol": xatol}), repeat)
    print(f"Brent on the omega residual: minimize_bounded {1e3 * t_mine:.3f} ms "
          f"({mine[2]} evaluations), scipy minimize_scalar {1e3 * t_ref:.3f} ms "
          f"({ref.nfev}); same minimiser bitwise: {mine[0] == ref.x}")

    # the precession fit on the true-sign normals
    all_fns = normals_for_toss(meas, truth.meta)
    by_frame = {int(f.frame): f for f in all_fns}
    sr = signs_mod.resolve_signs(all_fns)
    k = sr.kept
    nv, tt = sr.normals[k], sr.t[k]
    se_t = np.array([by_frame[int(f)].se_tilt for f in sr.frames[k]])
    se_a = np.array([by_frame[int(f)].se_azimuth for f in sr.frames[k]])
    init = model_mod.initial_guess(nv, tt, omega=sr.model.omega)
    bounds = (0.95 * sr.model.omega, 1.05 * sr.model.omega)

    def lm():
        return model_mod.fit_precession(nv, tt, se_tilt=se_t, se_azimuth=se_a, init=init,
                                        omega_bounds=bounds)

    fit = lm()
    t_lm = _best(lm, repeat)
    # scipy's least_squares on the same residuals: the fit's parameterisation and box,
    # taken from one evaluation inside fit_precession (its x0, bounds and x_scale)
    captured: dict = {}
    orig = model_mod._levenberg_marquardt

    def capture(res, x0, x_scale, lower, upper, **kw):
        captured.update(res=res, x0=x0, x_scale=x_scale, lower=lower, upper=upper, kw=kw)
        return orig(res, x0, x_scale, lower, upper, **kw)

    model_mod._levenberg_marquardt = capture
    try:
        lm()
    finally:
        model_mod._levenberg_marquardt = orig
    c = captured
    res = c["res"]

    def ls():
        return least_squares(lambda x: res(x, False)[0], c["x0"], jac=lambda x: res(x)[1],
                             bounds=(c["lower"], c["upper"]), loss=c["kw"]["loss"],
                             f_scale=c["kw"]["f_scale"], x_scale=c["x_scale"],
                             method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12)

    sol = ls()
    t_ls = _best(ls, repeat)
    x_lm, _ = orig(res, c["x0"], c["x_scale"], c["lower"], c["upper"], **c["kw"])
    print(f"precession fit ({len(tt)} frames): Levenberg-Marquardt {1e3 * t_lm:.2f} ms "
          f"(whole fit_precession), scipy least_squares {1e3 * t_ls:.2f} ms (the solve "
          f"alone, {sol.nfev} evaluations); |delta psi| {abs(sol.x[2] - x_lm[2]):.2e} rad "
          f"(psi {fit.psi:.7f})")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--toss", type=Path, default=ROOT / "data" / "toss27")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    wall, heavy = _toss_run(args.toss, args.repeat)
    print(f"coinvision report {args.toss} --no-plots: {wall:.2f} s wall (best of "
          f"{args.repeat}); heavy modules imported: {heavy or 'none'}")
    for module, prelude, label in (
            ("scipy.optimize", PRELUDE, "after the single-toss run's imports"),
            ("pandas", PRELUDE, "after the single-toss run's imports"),
            ("scipy.special", "", "in a bare interpreter (a resumed batch)"),
            ("scipy.special", "import numpy", "after numpy")):
        print(f"import {module:15s} {_import_ms(module, prelude, args.repeat):8.1f} ms  "
              f"{label}")
    _runtime(max(args.repeat, 5))


if __name__ == "__main__":
    main()

"""Batch statistics: ψ and p(ψ) over the tosses that were analysed, and the mean p's interval.

The mean p(ψ) and its 95% interval
----------------------------------
Each toss *i* reports p_i with a 95% interval [lo_i, hi_i]; its standard error is taken as
se_i = (hi_i − lo_i) / (2 · 1.95996). Model p_i = μ + b_i + e_i: b_i the toss-to-toss spread
(variance τ²; tosses really differ), e_i the measurement error (variance se_i²). The
estimate of μ is the plain mean p̄ (every toss counts once, as in the paper's Table 1), whose
variance is (τ² + mean se_i²) / n. With s² the sample variance of the p_i, the moment
estimate of the between-toss variance is τ̂² = max(0, s² − mean se_i²), so

    se(p̄)² = max(s², mean se_i²) / n,

i.e. the spread of the p_i when it exceeds what the per-toss intervals explain, else the
per-toss intervals themselves (a batch of one toss gives back that toss's interval width).
The interval is p̄ ± t₀.₉₇₅,ₙ₋₁ · se(p̄) (Student t, n − 1 degrees of freedom; the normal
quantile for n = 1), clipped to [0, 1]. Tosses without a p interval contribute only to s².
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

Z975 = 1.959963984540054


@dataclass(frozen=True)
class MeanInterval:
    """A mean with its standard error and 95% interval (same units as the data)."""

    mean: float
    se: float
    lo: float
    hi: float
    se_measurement: float
    sd_between: float
    n: int


def _finite(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float):
        try:
            x = float(x)
        except (TypeError, ValueError):
            return None
    x = float(x)
    return x if math.isfinite(x) else None


def _t975(dof: int) -> float:
    """t₀.₉₇₅ with ``dof`` degrees of freedom (the normal quantile for ``dof < 1``):
    scipy's ``stdtrit``, from the table of its values in :mod:`coinvision.batch._t975` up to
    400 degrees of freedom (no scipy import), else from scipy itself."""
    if dof < 1:
        return Z975
    from coinvision.batch._t975 import T975

    if dof <= len(T975):
        return T975[dof - 1]
    from scipy.special import stdtrit

    return float(stdtrit(dof, 0.975))


def mean_with_interval(values: Sequence[float],
                       intervals: Sequence[tuple[float, float] | None]) -> MeanInterval:
    """The mean of ``values`` with a 95% interval propagating per-value 95% ``intervals``.

    Parameters
    ----------
    values : sequence of float
        The per-toss estimates (n ≥ 1).
    intervals : sequence of (lo, hi) or None
        Each estimate's 95% interval, or None where there is none.

    Returns
    -------
    MeanInterval
        See the module docstring for the rule; ``lo``/``hi`` are clipped to [0, 1] (for p).
    """
    n = len(values)
    if n == 0:
        raise ValueError("mean_with_interval needs at least one value")
    mean = math.fsum(values) / n
    var_s = statistics.variance(values) if n > 1 else 0.0
    ses = [(hi - lo) / (2 * Z975) for iv in intervals if iv is not None for lo, hi in [iv]]
    var_meas = math.fsum(se * se for se in ses) / len(ses) if ses else 0.0
    se = math.sqrt(max(var_s, var_meas) / n)
    half = _t975(n - 1) * se
    return MeanInterval(mean=mean, se=se, lo=max(0.0, mean - half), hi=min(1.0, mean + half),
                        se_measurement=math.sqrt(var_meas),
                        sd_between=math.sqrt(max(0.0, var_s - var_meas)), n=n)


def _sd(values: Sequence[float]) -> float | None:
    return statistics.stdev(values) if len(values) > 1 else None


def batch_statistics(rows: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """The numbers of a batch's summary.json (without the tables), from its tosses.csv rows.

    Keys: ``tosses``, ``ok``, ``uncertain``, ``error`` (counts; only ``ok`` tosses enter the
    statistics); ``psi_n``, ``psi_mean``, ``psi_sd`` (rad,
    sample sd); ``p_n``, ``p_mean``, ``p_median``, ``p_sd``; ``p_mean_se``, ``p_mean_ci95``
    [lo, hi], ``p_se_measurement`` (rms per-toss se), ``p_sd_between`` (see the module
    docstring); ``errors`` {toss: reason}. Statistics are None where there are no values.
    """
    rows = list(rows)
    ok = [r for r in rows if r.get("status") == "ok"]
    n_uncertain = sum(r.get("status") == "uncertain" for r in rows)
    psi = [v for r in ok if (v := _finite(r.get("psi"))) is not None]
    p_rows = [(v, r) for r in ok if (v := _finite(r.get("p"))) is not None]
    p = [v for v, _ in p_rows]
    intervals: list[tuple[float, float] | None] = []
    for _, r in p_rows:
        lo, hi = _finite(r.get("p_ci95_lo")), _finite(r.get("p_ci95_hi"))
        intervals.append((lo, hi) if lo is not None and hi is not None and hi >= lo else None)
    out: dict[str, Any] = {
        "tosses": len(rows), "ok": len(ok), "uncertain": n_uncertain,
        "error": len(rows) - len(ok) - n_uncertain,
        "psi_n": len(psi),
        "psi_mean": statistics.fmean(psi) if psi else None,
        "psi_sd": _sd(psi),
        "p_n": len(p),
        "p_mean": statistics.fmean(p) if p else None,
        "p_median": statistics.median(p) if p else None,
        "p_sd": _sd(p),
        "p_mean_se": None, "p_mean_ci95": None, "p_se_measurement": None, "p_sd_between": None,
    }
    if p:
        mi = mean_with_interval(p, intervals)
        out.update(p_mean_se=mi.se, p_mean_ci95=[mi.lo, mi.hi],
                   p_se_measurement=mi.se_measurement, p_sd_between=mi.sd_between)
    out["errors"] = {str(r["toss"]): str(r.get("error") or "") for r in rows
                     if r.get("status") != "ok"}
    return out


def as_dict(mi: MeanInterval) -> dict[str, Any]:
    """A MeanInterval as a plain dict."""
    return asdict(mi)

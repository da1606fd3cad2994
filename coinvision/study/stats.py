"""The statistics of a study: pure functions of arrays, no I/O.

A study is many tosses grouped by thrower (the cluster). For toss i of thrower j there is a
predicted same-side probability p_ij (from the footage: p(ψ), Theorem 2 of Diaconis, Holmes &
Montgomery 2007) and, where it was recorded, the observed outcome y_ij (1: landed as it
started). The functions here give

- binomial intervals of an observed rate (:func:`clopper_pearson`, :func:`wilson`);
- the mean predicted p with an interval that respects the clustering by thrower
  (:func:`cluster_mean`: a ratio estimator with the cluster-robust CR1 standard error and a
  t quantile with J − 1 degrees of freedom, J the number of throwers);
- the between-thrower variation: a normal random-effects model of the predicted p fitted by
  REML (:func:`random_effects_normal`), and a logit-normal random-effects model of the
  outcomes fitted by maximum likelihood with Gauss–Hermite quadrature
  (:func:`random_effects_logit_normal`); both with scipy;
- the test of predicted against observed (:func:`compare_predicted_observed`): observed minus
  expected same-side count, with a cluster-robust variance (valid whatever the thrower
  heterogeneity), and a per-thrower heterogeneity χ².

Probabilities are dimensionless in [0, 1]; "sd" is a standard deviation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ClusterMean",
    "PredictedVsObserved",
    "RandomEffects",
    "clopper_pearson",
    "cluster_mean",
    "compare_predicted_observed",
    "group_index",
    "random_effects_logit_normal",
    "random_effects_normal",
    "wilson",
]


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Clopper–Pearson (exact) interval of a binomial rate k/n.

    Parameters
    ----------
    k, n : int
        Successes and trials, 0 ≤ k ≤ n, n ≥ 1.
    level : float
        Coverage (default 0.95).

    Returns
    -------
    (lo, hi) : tuple of float
        Beta quantiles B(α/2; k, n−k+1) and B(1−α/2; k+1, n−k); 0 and 1 at the ends.
    """
    from scipy.stats import beta

    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n and n >= 1, got k={k}, n={n}")
    a = 1.0 - level
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def wilson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate k/n (see :func:`clopper_pearson`)."""
    from scipy.stats import norm

    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n and n >= 1, got k={k}, n={n}")
    z = float(norm.ppf(0.5 + level / 2))
    r = k / n
    den = 1 + z * z / n
    centre = (r + z * z / (2 * n)) / den
    half = z * math.sqrt(r * (1 - r) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def group_index(groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(labels, index): the distinct group labels (sorted) and each element's group number."""
    labels, index = np.unique(np.asarray(groups), return_inverse=True)
    return labels, index.ravel()


@dataclass(frozen=True)
class ClusterMean:
    """The mean of per-toss values with a cluster-robust interval.

    Attributes
    ----------
    mean : float
        Σ x / n over all tosses (each toss weighs the same).
    se : float
        Cluster-robust (CR1) standard error; NaN with fewer than two clusters.
    ci95 : tuple of float or None
        mean ± t_{J−1, 0.975}·se; None with fewer than two clusters.
    n, clusters : int
        Tosses and clusters (throwers).
    """

    mean: float
    se: float
    ci95: tuple[float, float] | None
    n: int
    clusters: int


def cluster_mean(x: np.ndarray, groups: np.ndarray, level: float = 0.95) -> ClusterMean:
    """Mean of ``x`` with the CR1 cluster-robust standard error over ``groups``.

    The estimator is the ratio Σ_j S_j / Σ_j n_j (S_j the sum of cluster j); its variance
    by linearisation is J/(J−1) · Σ_j (S_j − n_j·mean)² / n², and the interval uses a t
    quantile with J − 1 degrees of freedom (J clusters). With one cluster there is no
    interval (the clusters' variation cannot be estimated).
    """
    from scipy.stats import t as t_dist

    x = np.asarray(x, dtype=float)
    if x.size == 0:
        raise ValueError("no values")
    labels, idx = group_index(groups)
    j = labels.size
    n = x.size
    mean = float(x.mean())
    if j < 2:
        return ClusterMean(mean, float("nan"), None, n, j)
    resid = np.bincount(idx, weights=x - mean, minlength=j)
    se = math.sqrt(j / (j - 1) * float(np.sum(resid**2))) / n
    q = float(t_dist.ppf(0.5 + level / 2, j - 1))
    return ClusterMean(mean, se, (mean - q * se, mean + q * se), n, j)


@dataclass(frozen=True)
class RandomEffects:
    """A fitted one-way random-effects model (between-thrower variation).

    Attributes
    ----------
    model : str
        Which model and fit.
    mean : float
        The population mean on the model's scale (p for the normal model; the logit of the
        rate for the logit-normal one).
    sd_between : float
        Between-thrower standard deviation on the model's scale.
    sd_between_rate : float
        The same on the probability scale (equal to ``sd_between`` for the normal model;
        by the delta method, sd·r(1−r), for the logit-normal one, r the median rate).
    sd_within : float or None
        Within-thrower sd (normal model only).
    sd_between_ci95 : tuple of float or None
        Profile-likelihood 95% interval of ``sd_between`` (χ²₁ cut, lower end 0 when the
        boundary is inside it).
    lr_test_p : float
        p-value of the likelihood-ratio test of sd_between = 0 (½χ²₀ + ½χ²₁ mixture).
    converged : bool
    """

    model: str
    mean: float
    sd_between: float
    sd_between_rate: float
    sd_within: float | None
    sd_between_ci95: tuple[float, float] | None
    lr_test_p: float
    converged: bool


def _profile_ci(nll_of_sd: Callable[[float], float], sd_hat: float, nll_hat: float,
                scale: float) -> tuple[float, float] | None:
    """Where the profile negative log-likelihood rises 1.92 (χ²₁ 95%) from its minimum."""
    from scipy.optimize import brentq

    cut = nll_hat + 1.920729
    def f(s: float) -> float:
        return nll_of_sd(s) - cut

    try:
        lo = 0.0 if f(0.0) <= 0 else brentq(f, 0.0, sd_hat, xtol=1e-10 * scale)
        hi_b = max(sd_hat, scale) * 2
        for _ in range(40):
            if f(hi_b) > 0:
                break
            hi_b *= 2
        else:
            return None
        hi = brentq(f, sd_hat, hi_b, xtol=1e-10 * scale)
    except (ValueError, RuntimeError):
        return None
    return float(lo), float(hi)


def _lr_p(nll0: float, nll1: float) -> float:
    from scipy.stats import chi2

    stat = max(0.0, 2.0 * (nll0 - nll1))
    return float(0.5 * chi2.sf(stat, 1)) if stat > 0 else 1.0


def random_effects_normal(x: np.ndarray, groups: np.ndarray) -> RandomEffects:
    """One-way normal random-effects model x_ij = μ + b_j + e_ij, fitted by REML.

    b_j ~ N(0, σ_b²), e_ij ~ N(0, σ_w²). The REML log-likelihood uses the sufficient
    statistics (n_j, mean_j, within sum of squares W_j): the group means are independent
    N(μ, σ_b² + σ_w²/n_j), W_j/σ_w² ~ χ²_{n_j−1}, μ is profiled out by generalised least
    squares. Minimised over (log σ_b, log σ_w) with scipy's L-BFGS-B; the fit with σ_b = 0
    gives the likelihood-ratio test.

    Raises
    ------
    ValueError
        Fewer than two groups, or no group with two values (σ_w not estimable).
    """
    from scipy.optimize import minimize, minimize_scalar

    x = np.asarray(x, dtype=float)
    labels, idx = group_index(groups)
    j = labels.size
    n_j = np.bincount(idx, minlength=j).astype(float)
    if j < 2:
        raise ValueError("need at least two throwers")
    m_j = np.bincount(idx, weights=x, minlength=j) / n_j
    w = float(np.sum((x - m_j[idx]) ** 2))
    df_w = float(np.sum(n_j - 1))
    if df_w < 1:
        raise ValueError("need a thrower with at least two tosses")
    scale = float(np.std(x)) or 1.0

    def nll(sb: float, sw: float) -> tuple[float, float]:
        v = sb * sb + sw * sw / n_j
        wt = 1.0 / v
        mu = float(np.sum(wt * m_j) / np.sum(wt))
        ll = (-0.5 * np.sum(np.log(v)) - 0.5 * np.sum(wt * (m_j - mu) ** 2)
              - 0.5 * df_w * math.log(sw * sw) - 0.5 * w / (sw * sw)
              - 0.5 * math.log(float(np.sum(wt))))
        return -float(ll), mu

    def f(theta: np.ndarray) -> float:
        return nll(math.exp(theta[0]), math.exp(theta[1]))[0]

    sw0 = math.sqrt(w / df_w) if w > 0 else scale * 1e-3
    sb0 = max(float(np.std(m_j)), sw0 * 0.1, 1e-12)
    res = minimize(f, np.log([sb0, sw0]), method="L-BFGS-B")
    sb, sw = float(np.exp(res.x[0])), float(np.exp(res.x[1]))
    nll_hat, mu = nll(sb, sw)
    if sb < 1e-6 * sw:
        sb = 0.0
        nll_hat, mu = nll(0.0, sw)

    def prof(s: float) -> float:
        r = minimize_scalar(lambda lw: nll(s, math.exp(lw))[0],
                            bracket=(math.log(sw) - 0.5, math.log(sw) + 0.5))
        return float(r.fun)

    nll0 = prof(0.0)
    ci = _profile_ci(prof, sb, min(nll_hat, nll0 if sb == 0 else nll_hat), scale)
    return RandomEffects(model="normal random effects on the predicted p (REML)", mean=mu,
                         sd_between=sb, sd_between_rate=sb, sd_within=sw,
                         sd_between_ci95=ci, lr_test_p=_lr_p(nll0, nll_hat),
                         converged=bool(res.success))


def _expit(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-z))


def random_effects_logit_normal(k: np.ndarray, n: np.ndarray, *,
                                quad_points: int = 40) -> RandomEffects:
    """Logit-normal random-effects model of same-side counts, fitted by maximum likelihood.

    Thrower j's outcomes are Binomial(n_j, r_j) with logit r_j = β + u_j, u_j ~ N(0, τ²).
    The marginal likelihood of each thrower is integrated over u_j by Gauss–Hermite
    quadrature (``quad_points`` nodes) and maximised over (β, log τ) with scipy.

    Parameters
    ----------
    k, n : array_like of int, shape (J,)
        Same-side counts and tosses with a recorded outcome, per thrower (n_j ≥ 1).

    Raises
    ------
    ValueError
        Fewer than two throwers with outcomes.
    """
    from scipy.optimize import minimize, minimize_scalar
    from scipy.special import gammaln

    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    if k.size < 2:
        raise ValueError("need outcomes from at least two throwers")
    nodes, weights = np.polynomial.hermite.hermgauss(quad_points)
    lw = np.log(weights / math.sqrt(math.pi))
    logc = gammaln(n + 1) - gammaln(k + 1) - gammaln(n - k + 1)

    def nll(beta: float, tau: float) -> float:
        z = beta + math.sqrt(2.0) * tau * nodes[None, :]
        # log r and log(1 − r) without overflow
        lr = -np.logaddexp(0.0, -z)
        l1r = -np.logaddexp(0.0, z)
        ll = k[:, None] * lr + (n - k)[:, None] * l1r + lw[None, :]
        mx = ll.max(axis=1, keepdims=True)
        return -float(np.sum(logc + mx[:, 0] + np.log(np.sum(np.exp(ll - mx), axis=1))))

    rate = float((k.sum() + 0.5) / (n.sum() + 1.0))
    b0 = math.log(rate / (1 - rate))
    res = minimize(lambda th: nll(th[0], math.exp(th[1])), [b0, math.log(0.1)],
                   method="Nelder-Mead", options={"xatol": 1e-7, "fatol": 1e-9,
                                                  "maxiter": 4000})
    beta, tau = float(res.x[0]), float(math.exp(res.x[1]))
    nll_hat = float(res.fun)

    def prof(s: float) -> float:
        r = minimize_scalar(lambda b: nll(b, s), bracket=(beta - 0.1, beta + 0.1))
        return float(r.fun)

    nll0 = prof(0.0)
    if nll0 <= nll_hat or tau < 1e-5:
        tau, nll_hat = 0.0, min(nll0, nll_hat)
        beta = float(minimize_scalar(lambda b: nll(b, 0.0), bracket=(b0 - 0.1, b0 + 0.1)).x)
    ci = _profile_ci(prof, tau, nll_hat, 0.1)
    r = float(_expit(np.asarray(beta)))
    return RandomEffects(model="logit-normal random effects on the observed outcomes "
                         "(ML, Gauss-Hermite)", mean=beta, sd_between=tau,
                         sd_between_rate=tau * r * (1 - r), sd_within=None,
                         sd_between_ci95=ci, lr_test_p=_lr_p(nll0, nll_hat),
                         converged=bool(res.success))


@dataclass(frozen=True)
class PredictedVsObserved:
    """The test of the predicted same-side probabilities against the observed outcomes.

    Attributes
    ----------
    n : int
        Tosses with both a prediction and an outcome.
    observed, expected : float
        Σ y and Σ p over them.
    difference : float
        (observed − expected)/n: the observed rate's excess over the predicted.
    difference_ci95 : tuple of float or None
        Its cluster-robust 95% interval (t with J − 1 degrees of freedom).
    z, p_value : float
        The cluster-robust statistic (O − E)/√(J/(J−1)·Σ_j (O_j − E_j)²) and its two-sided
        p-value from t_{J−1}; under H0 (y ~ Bernoulli(p) independently) it is valid whatever
        the throwers differ in.
    z_binomial, p_value_binomial : float
        The same with the model variance Σ p(1−p) (no clustering), normal reference.
    heterogeneity_chi2, heterogeneity_df, heterogeneity_p : float
        Σ_j (O_j − E_j)²/Σ_i p(1−p) over throwers, χ² with J degrees of freedom: do the
        throwers depart from their predictions differently?
    throwers : int
    """

    n: int
    observed: float
    expected: float
    difference: float
    difference_ci95: tuple[float, float] | None
    z: float
    p_value: float
    z_binomial: float
    p_value_binomial: float
    heterogeneity_chi2: float
    heterogeneity_df: int
    heterogeneity_p: float
    throwers: int


def compare_predicted_observed(p: np.ndarray, y: np.ndarray,
                               groups: np.ndarray) -> PredictedVsObserved:
    """Observed same-side outcomes ``y`` (0/1) against predictions ``p``, by thrower.

    Raises
    ------
    ValueError
        No tosses, or mismatched lengths.
    """
    from scipy.stats import chi2, norm
    from scipy.stats import t as t_dist

    p = np.asarray(p, dtype=float)
    y = np.asarray(y, dtype=float)
    if p.shape != y.shape or p.size == 0:
        raise ValueError("need equal, non-empty arrays of predictions and outcomes")
    labels, idx = group_index(groups)
    j = labels.size
    n = p.size
    o, e = float(y.sum()), float(p.sum())
    d = y - p
    d_j = np.bincount(idx, weights=d, minlength=j)
    v_j = np.bincount(idx, weights=p * (1 - p), minlength=j)
    v_bin = float(v_j.sum())
    z_bin = (o - e) / math.sqrt(v_bin) if v_bin > 0 else float("nan")
    p_bin = float(2 * norm.sf(abs(z_bin))) if math.isfinite(z_bin) else float("nan")
    if j >= 2:
        v_cr = j / (j - 1) * float(np.sum(d_j**2))
        z = (o - e) / math.sqrt(v_cr) if v_cr > 0 else float("nan")
        pv = float(2 * t_dist.sf(abs(z), j - 1)) if math.isfinite(z) else float("nan")
        q = float(t_dist.ppf(0.975, j - 1))
        se = math.sqrt(v_cr) / n
        ci = ((o - e) / n - q * se, (o - e) / n + q * se)
    else:
        z, pv, ci = float("nan"), float("nan"), None
    ok = v_j > 0
    het = float(np.sum(d_j[ok] ** 2 / v_j[ok]))
    het_df = int(ok.sum())
    het_p = float(chi2.sf(het, het_df)) if het_df else float("nan")
    return PredictedVsObserved(n=n, observed=o, expected=e, difference=(o - e) / n,
                               difference_ci95=ci, z=z, p_value=pv, z_binomial=z_bin,
                               p_value_binomial=p_bin, heterogeneity_chi2=het,
                               heterogeneity_df=het_df, heterogeneity_p=het_p, throwers=j)

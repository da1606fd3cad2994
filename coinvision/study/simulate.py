"""A study simulator without rendering: many throwers, their ψ, spins and flights, outcomes.

Each thrower j has a ψ distribution shaped like the paper's Table 2 (27 estimates, mean 1.446,
sd 0.097): ψ_ij = μ_j + s_j·z_ij, z drawn from the 27 standardised Table-2 values plus a small
normal jitter (``jitter``, in z units), μ_j ~ N(``psi_centre``, ``between_psi_sd``²) and
log s_j ~ N(log ``psi_spread``, ``spread_sd_log``²). Each thrower also has a typical spin
(rev/s) and flight time (s); the tosses vary about them.

The outcome of each toss comes from the exact torque-free motion (the closed form of
``docs/conventions.md`` §3): with K the lab's up direction, the heads normal

    N(t) = cos ψ·M̂ + sin ψ·(cos(ω_N t)·Ĝ₁ + sin(ω_N t)·Ĝ₂),  Ĝ₁ = (N₀ − cos ψ·M̂)/sin ψ,
    Ĝ₂ = M̂ × Ĝ₁,

so τ(T) = N(T)·K at the catch (time T after the release) says which face is up, and the toss
lands as it started when sign τ(T) = sign τ(0). N₀ is ±K (heads or tails up) tilted by a
random ``start_tilt_sd_deg``; M̂ is at ψ from N₀ at a uniform azimuth. Everything is
vectorised: 10⁴ tosses take milliseconds.

A planted extra same-side bias b (``bias``) turns a different-side outcome into a same-side
one with probability b/(1 − p_true), so that Pr(same side) = p_true + b exactly (p_true the
probability over a uniform phase, p(ψ, φ) of Theorem 2*, for the toss's start).

The predicted p is p(ψ̂) (Theorem 2) of a measured ψ̂ = ψ + N(0, ``psi_noise``²), as the
footage would give it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from coinvision.physics.probability import p_same_side, p_same_side_general

#: The paper's Table 2: the 27 estimates of ψ (rad), mean 1.446, sd 0.097.
TABLE2_PSI = np.array([
    1.3697, 1.2125, 1.4682, 1.2778, 1.3103, 1.2611, 1.5528, 1.4478, 1.5211, 1.5182, 1.5100,
    1.2560, 1.4797, 1.4829, 1.4705, 1.5228, 1.4696, 1.5114, 1.5102, 1.4983, 1.4962, 1.4603,
    1.5176, 1.4408, 1.4519, 1.5489, 1.4800,
])

_Z = (TABLE2_PSI - TABLE2_PSI.mean()) / TABLE2_PSI.std(ddof=1)


@dataclass(frozen=True)
class StudyDesign:
    """What to simulate. Angles in rad unless named ``_deg``; times in s.

    Parameters
    ----------
    n_throwers, tosses_per_thrower : int
        Throwers and tosses each (``tosses_per_thrower`` may also be set per thrower by
        :func:`simulate_study`'s ``n_per_thrower``).
    psi_centre : float
        Population mean of the throwers' mean ψ (default: Table 2's mean, 1.446).
    between_psi_sd : float
        sd of the throwers' mean ψ (default 0.05).
    psi_spread : float
        Typical within-thrower sd of ψ (default Table 2's, 0.097).
    spread_sd_log : float
        sd of the log of the within-thrower sd across throwers (default 0.2).
    jitter : float
        Normal jitter added to the Table-2 z values, in z units (default 0.1).
    rev_s_range : tuple of float
        Throwers' typical ω_N/2π drawn uniformly from this range (default the paper's
        natural tosses, 36–40 rev/s); ``rev_s_sd`` the toss-to-toss sd (default 1).
    flight_range : tuple of float
        Throwers' typical flight time drawn uniformly from this range (default 0.44–0.56 s);
        ``flight_sd`` the toss-to-toss sd (default 0.03 s).
    start_tilt_sd_deg : float
        sd of the start normal's tilt from ±K, degrees (default 0: the paper's Theorem 2).
    heads_up_fraction : float
        Chance that a toss starts heads up (default 0.5).
    psi_noise : float
        sd of the measurement error of ψ (default 0.0005 rad, the footage's accuracy).
    bias : float
        Planted extra same-side probability (default 0: the model holds).
    bias_sd : float
        sd across throwers of a thrower's own extra same-side probability b_j ~ N(bias,
        bias_sd²) (default 0); Pr(same side) = p_true + b_j, clipped to [0, 1].
    outcome_fraction : float
        Chance that a toss's outcome was recorded (default 1).
    """

    n_throwers: int = 48
    tosses_per_thrower: int = 200
    psi_centre: float = float(TABLE2_PSI.mean())
    between_psi_sd: float = 0.05
    psi_spread: float = float(TABLE2_PSI.std(ddof=1))
    spread_sd_log: float = 0.2
    jitter: float = 0.1
    rev_s_range: tuple[float, float] = (36.0, 40.0)
    rev_s_sd: float = 1.0
    flight_range: tuple[float, float] = (0.44, 0.56)
    flight_sd: float = 0.03
    start_tilt_sd_deg: float = 0.0
    heads_up_fraction: float = 0.5
    psi_noise: float = 0.0005
    bias: float = 0.0
    bias_sd: float = 0.0
    outcome_fraction: float = 1.0

    def __post_init__(self) -> None:
        if self.n_throwers < 1 or self.tosses_per_thrower < 1:
            raise ValueError("need at least one thrower and one toss")
        if not -0.5 < self.bias < 0.5 or not 0.0 <= self.bias_sd < 0.25:
            raise ValueError(f"need -0.5 < bias < 0.5 and 0 <= bias_sd < 0.25, got "
                             f"{self.bias!r}, {self.bias_sd!r}")
        if not 0.0 <= self.outcome_fraction <= 1.0:
            raise ValueError("outcome_fraction must be in [0, 1]")


@dataclass(frozen=True, eq=False)
class SimulatedStudy:
    """Tosses of a simulated study (arrays of one entry per toss) and its truth.

    Attributes
    ----------
    thrower : numpy.ndarray of str
        Thrower label per toss (``T01`` …).
    psi, psi_measured : numpy.ndarray
        True and measured ψ, rad.
    phi : numpy.ndarray
        φ = ∠(K, M̂), rad.
    rev_s, flight_time : numpy.ndarray
        ω_N/2π (rev/s) and the time from release to catch (s).
    p_predicted : numpy.ndarray
        p(ψ̂), Theorem 2, from the measured ψ.
    p_true : numpy.ndarray
        The toss's same-side probability over a uniform phase for its start (p(ψ, φ) for
        heads up, 1 − p(ψ, φ) for tails up), plus the planted bias.
    start_face, landed_face : numpy.ndarray of str
        ``heads``/``tails`` at the release and at the catch; ``landed_face`` is ``""`` where
        the outcome was not recorded.
    same_side : numpy.ndarray of float
        1.0 landed as started, 0.0 not, NaN not recorded.
    thrower_mean_p : dict of str to float
        Each thrower's exact mean p(ψ) (quadrature over the thrower's ψ distribution).
    population_mean_p, population_sd_p : float
        Mean and sd of the throwers' mean p over the thrower population (quadrature).
    population_sd_logit : float
        sd over the population of the logit of the throwers' same-side propensity (their
        mean p plus their own bias b_j).
    """

    thrower: np.ndarray
    psi: np.ndarray
    psi_measured: np.ndarray
    phi: np.ndarray
    rev_s: np.ndarray
    flight_time: np.ndarray
    p_predicted: np.ndarray
    p_true: np.ndarray
    start_face: np.ndarray
    landed_face: np.ndarray
    same_side: np.ndarray
    thrower_mean_p: dict[str, float]
    population_mean_p: float
    population_sd_p: float
    population_sd_logit: float

    def records(self) -> list[dict[str, object]]:
        """One dict per toss, as :func:`coinvision.study.analysis.analyse_study` takes them."""
        out = []
        for i in range(self.thrower.size):
            out.append({
                "toss": f"s{i:05d}", "status": "ok", "thrower": str(self.thrower[i]),
                "session": None, "psi": float(self.psi_measured[i]),
                "p": float(self.p_predicted[i]), "start_face": str(self.start_face[i]),
                "landed_face": str(self.landed_face[i]) or None,
            })
        return out


def tau_at(psi: np.ndarray, n0: np.ndarray, m_hat: np.ndarray, omega_t: np.ndarray,
           up: np.ndarray) -> np.ndarray:
    """τ = N·K after the normal has turned by ω_N·t about M̂ (closed form above).

    Parameters
    ----------
    psi : array_like, shape (n,)
        ψ = ∠(N₀, M̂), rad (0 < ψ < π).
    n0, m_hat : array_like, shape (n, 3)
        Unit start normal and unit angular-momentum direction.
    omega_t : array_like, shape (n,)
        ω_N·t, rad.
    up : array_like, shape (3,)
        Unit up direction K.
    """
    psi = np.asarray(psi, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    g1 = (n0 - c[:, None] * m_hat) / s[:, None]
    g2 = np.cross(m_hat, g1)
    k = np.asarray(up, dtype=float)
    return c * (m_hat @ k) + s * (np.cos(omega_t) * (g1 @ k) + np.sin(omega_t) * (g2 @ k))


def _thrower_mean_p(mu: np.ndarray, s: np.ndarray, jitter: float) -> np.ndarray:
    """Exact mean p(ψ) of throwers with ψ = μ + s·(z_k + jitter·ε), z_k Table 2's, ε ~ N(0, 1)."""
    x, w = np.polynomial.hermite_e.hermegauss(24)
    w = w / w.sum()
    z = (_Z[:, None] + jitter * x[None, :]).ravel()
    wz = np.broadcast_to(w[None, :] / _Z.size, (_Z.size, x.size)).ravel()
    psi = np.clip(mu[:, None] + s[:, None] * z[None, :], 0.0, math.pi)
    return np.asarray(p_same_side(psi)) @ wz


def population_truth(design: StudyDesign) -> tuple[float, float, float]:
    """(mean, sd, sd of logit) of the throwers' mean p over the thrower population.

    Gauss–Hermite quadrature (40 × 40 nodes) over μ_j and log s_j.
    """
    x, w = np.polynomial.hermite_e.hermegauss(40)
    w = w / w.sum()
    mu = design.psi_centre + design.between_psi_sd * x
    s = design.psi_spread * np.exp(design.spread_sd_log * x)
    mm, ss = np.meshgrid(mu, s, indexing="ij")
    ww = np.outer(w, w).ravel()
    m = _thrower_mean_p(mm.ravel(), ss.ravel(), design.jitter)
    mean = float(ww @ m)
    sd = math.sqrt(max(0.0, float(ww @ (m - mean) ** 2)))
    lg = np.log(m / (1 - m))
    sd_logit = math.sqrt(max(0.0, float(ww @ (lg - ww @ lg) ** 2)))
    return mean, sd, sd_logit


@functools.lru_cache(maxsize=16)
def _outcome_sd_logit(design: StudyDesign, n: int = 20000) -> float:
    """sd over the thrower population of logit(thrower mean p + b_j): Monte Carlo with ``n``
    throwers (fixed seed; relative error about 1/√(2n) = 0.5%)."""
    rng = np.random.default_rng(12345)
    mu = design.psi_centre + design.between_psi_sd * rng.standard_normal(n)
    s = design.psi_spread * np.exp(design.spread_sd_log * rng.standard_normal(n))
    r = np.clip(_thrower_mean_p(mu, s, design.jitter)
                + design.bias + design.bias_sd * rng.standard_normal(n), 1e-6, 1 - 1e-6)
    return float(np.std(np.log(r / (1 - r)), ddof=1))


def _unit_perp(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing unit rows ``n`` (shape (m, 3)) to right-handed frames."""
    ref = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]),
                   np.array([[0.0, 0.0, 1.0]]))
    e1 = ref - np.sum(ref * n, axis=1, keepdims=True) * n
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(n, e1)


def simulate_study(design: StudyDesign, *, seed: int = 0,
                   n_per_thrower: np.ndarray | None = None) -> SimulatedStudy:
    """Draw a study of ``design`` (seeded); see the module docstring.

    Parameters
    ----------
    design : StudyDesign
    seed : int
        Seed of numpy's default generator.
    n_per_thrower : array_like of int, optional
        Tosses per thrower (overrides ``design.tosses_per_thrower``).
    """
    rng = np.random.default_rng(seed)
    j = design.n_throwers
    n_j = (np.full(j, design.tosses_per_thrower) if n_per_thrower is None
           else np.asarray(n_per_thrower, dtype=int))
    if n_j.shape != (j,) or np.any(n_j < 1):
        raise ValueError("n_per_thrower needs one positive count per thrower")
    labels = np.array([f"T{i + 1:02d}" for i in range(j)])
    mu = design.psi_centre + design.between_psi_sd * rng.standard_normal(j)
    spread = design.psi_spread * np.exp(design.spread_sd_log * rng.standard_normal(j))
    rev_j = rng.uniform(*design.rev_s_range, size=j)
    flight_j = rng.uniform(*design.flight_range, size=j)
    idx = np.repeat(np.arange(j), n_j)
    n = idx.size

    z = rng.choice(_Z, size=n) + design.jitter * rng.standard_normal(n)
    psi = np.clip(mu[idx] + spread[idx] * z, 1e-6, math.pi - 1e-6)
    rev_s = np.maximum(rev_j[idx] + design.rev_s_sd * rng.standard_normal(n), 1.0)
    flight = np.maximum(flight_j[idx] + design.flight_sd * rng.standard_normal(n), 0.05)
    heads = rng.random(n) < design.heads_up_fraction

    up = np.array([0.0, 1.0, 0.0])
    tilt = np.radians(design.start_tilt_sd_deg) * rng.standard_normal(n)
    az = rng.uniform(0.0, 2 * math.pi, n)
    n_start = np.column_stack([np.sin(tilt) * np.cos(az), np.cos(tilt),
                               np.sin(tilt) * np.sin(az)])
    n_start[~heads] *= -1.0
    e1, e2 = _unit_perp(n_start)
    alpha = rng.uniform(0.0, 2 * math.pi, n)
    m_hat = (np.cos(psi)[:, None] * n_start
             + np.sin(psi)[:, None] * (np.cos(alpha)[:, None] * e1
                                       + np.sin(alpha)[:, None] * e2))
    omega_t = 2 * math.pi * rev_s * flight
    tau0 = n_start @ up
    tau_t = tau_at(psi, n_start, m_hat, omega_t, up)
    same = np.sign(tau_t) == np.sign(tau0)

    phi = np.arccos(np.clip(m_hat @ up, -1.0, 1.0))
    p_heads = np.asarray(p_same_side_general(psi, phi))
    p_true = np.where(heads, p_heads, 1.0 - p_heads)
    b_j = design.bias + design.bias_sd * rng.standard_normal(j)
    if design.bias or design.bias_sd:
        b = b_j[idx]
        u = rng.random(n)
        up_flip = (~same) & (b > 0) & (u < b / np.maximum(1.0 - p_true, 1e-12))
        down_flip = same & (b < 0) & (u < -b / np.maximum(p_true, 1e-12))
        same = (same | up_flip) & ~down_flip
        p_true = np.clip(p_true + b, 0.0, 1.0)
    start_face = np.where(heads, "heads", "tails")
    landed = np.where(same, start_face, np.where(heads, "tails", "heads"))
    recorded = rng.random(n) < design.outcome_fraction
    landed = np.where(recorded, landed, "")
    same_side = np.where(recorded, same.astype(float), np.nan)

    psi_meas = np.clip(psi + design.psi_noise * rng.standard_normal(n), 0.0, math.pi)
    p_pred = np.asarray(p_same_side(psi_meas))
    m_j = _thrower_mean_p(mu, spread, design.jitter)
    pop_mean, pop_sd, pop_sd_logit = population_truth(design)
    if design.bias_sd:
        pop_sd_logit = _outcome_sd_logit(design)
    return SimulatedStudy(
        thrower=labels[idx], psi=psi, psi_measured=psi_meas, phi=phi, rev_s=rev_s,
        flight_time=flight, p_predicted=p_pred, p_true=p_true, start_face=start_face,
        landed_face=landed, same_side=same_side,
        thrower_mean_p={str(lab): float(v) for lab, v in zip(labels, m_j, strict=True)},
        population_mean_p=pop_mean, population_sd_p=pop_sd,
        population_sd_logit=pop_sd_logit)

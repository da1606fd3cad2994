"""Check the study statistics on simulated studies (no rendering): coverage, recovery, size,
power.

    python pipelines/studies/study_sim.py [--reps 100] [--throwers 48] [--tosses 200]
        [--bias 0.02] [--between-psi-sd 0.05] [--bias-sd 0] [--seed0 0] [--out DIR]
        [--study-figures DIR]

Each replication draws a study with coinvision.study.simulate (throwers with their own ψ
distributions shaped like the paper's Table 2, spins, flight times, outcomes from the exact
motion) and analyses it with coinvision.study.analysis, as ``coinvision study`` does. Prints:

- how often the pooled predicted p's 95% interval covers the simulated truth (the thrower
  population's mean p, by quadrature);
- the random-effects estimates of the between-thrower sd against the population's (the
  predicted p's sd; the outcomes' sd on the logit scale), the fraction within 25%;
- the test's rejection rate at 5% when the model holds, and with a planted extra same-side
  bias ``--bias``.

With ``--out DIR`` it also writes study_sim.json and study_sim.png (the figures).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from coinvision.study.analysis import analyse_arrays
from coinvision.study.simulate import StudyDesign, simulate_study


def replicate(design: StudyDesign, seed: int, bias: float) -> dict[str, float]:
    """One null study and one with the planted bias (same seed): the checked figures."""
    s = simulate_study(design, seed=seed)
    a = analyse_arrays(s.thrower, s.p_predicted, s.same_side)
    ci = a["pooled"]["p_predicted"]["ci95"]
    bp, bo = a["between_thrower_sd"]["predicted"], a["between_thrower_sd"]["observed"]
    sb = simulate_study(StudyDesign(**{**design.__dict__, "bias": bias}), seed=seed)
    ab = analyse_arrays(sb.thrower, sb.p_predicted, sb.same_side)
    return {
        "truth_mean_p": s.population_mean_p, "mean_p": a["pooled"]["p_predicted"]["mean"],
        "ci_lo": ci[0], "ci_hi": ci[1],
        "covered": float(ci[0] <= s.population_mean_p <= ci[1]),
        "truth_sd_p": s.population_sd_p, "sd_p": bp["sd"],
        "truth_sd_logit": s.population_sd_logit, "sd_logit_obs": bo["sd"],
        "sd_logit_obs_rate": bo["sd_rate"],
        "p_value_null": a["test"]["p_value"], "p_value_null_binomial":
            a["test"]["p_value_binomial"],
        "p_value_bias": ab["test"]["p_value"],
        "observed_rate": a["pooled"]["same_side_observed"]["rate"],
        "observed_rate_bias": ab["pooled"]["same_side_observed"]["rate"],
    }


def _figure(res: dict[str, np.ndarray], design: StudyDesign, out: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 3.4))
    FigureCanvasAgg(fig)
    ax = fig.subplots(1, 4)
    order = np.argsort(res["mean_p"])
    x = np.arange(order.size)
    cov = res["covered"][order].astype(bool)
    ax[0].errorbar(x[cov], res["mean_p"][order][cov],
                   yerr=[res["mean_p"][order][cov] - res["ci_lo"][order][cov],
                         res["ci_hi"][order][cov] - res["mean_p"][order][cov]],
                   fmt=".", ms=3, lw=0.6, color="tab:blue", label="covers")
    ax[0].errorbar(x[~cov], res["mean_p"][order][~cov],
                   yerr=[res["mean_p"][order][~cov] - res["ci_lo"][order][~cov],
                         res["ci_hi"][order][~cov] - res["mean_p"][order][~cov]],
                   fmt=".", ms=3, lw=0.6, color="tab:red", label="misses")
    ax[0].axhline(res["truth_mean_p"][0], color="k", lw=0.8, label="truth")
    ax[0].set(title=f"pooled predicted p, covered {cov.mean():.0%}", xlabel="replication")
    ax[0].legend(fontsize=7)
    ax[1].hist(res["sd_p"] / res["truth_sd_p"], bins=20, color="tab:blue")
    ax[1].axvspan(0.75, 1.25, color="0.9", zorder=0)
    ax[1].set(title="between-thrower sd of p: est / truth", xlabel="ratio")
    ax[2].hist(res["sd_logit_obs"] / res["truth_sd_logit"], bins=20, color="tab:orange")
    ax[2].axvspan(0.75, 1.25, color="0.9", zorder=0)
    ax[2].set(title="outcomes' logit sd: est / truth", xlabel="ratio")
    ax[3].hist([res["p_value_null"], res["p_value_bias"]], bins=np.linspace(0, 1, 21),
               label=["model holds", f"bias +{design.bias:g}"], color=["tab:blue", "tab:red"])
    ax[3].set(title="test p-values", xlabel="p-value")
    ax[3].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110, format="png")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=100)
    ap.add_argument("--throwers", type=int, default=48)
    ap.add_argument("--tosses", type=int, default=200)
    ap.add_argument("--bias", type=float, default=0.02)
    ap.add_argument("--between-psi-sd", type=float, default=0.05)
    ap.add_argument("--bias-sd", type=float, default=0.0,
                    help="sd of the throwers' own extra same-side probability (default 0)")
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--study-figures", type=Path, default=None, metavar="DIR",
                    help="also write study.json and the study figures of the first "
                    "replication (as coinvision study draws them) into DIR")
    args = ap.parse_args(argv)
    design = StudyDesign(n_throwers=args.throwers, tosses_per_thrower=args.tosses,
                         between_psi_sd=args.between_psi_sd, bias=0.0,
                         bias_sd=args.bias_sd)
    design = StudyDesign(**{**design.__dict__, "bias": args.bias})  # validated
    null = StudyDesign(**{**design.__dict__, "bias": 0.0})
    if args.study_figures:
        from coinvision.ioutil import atomic_write_json
        from coinvision.study.analysis import analyse_study
        from coinvision.study.figures import write_figures

        args.study_figures.mkdir(parents=True, exist_ok=True)
        first = analyse_study(simulate_study(null, seed=args.seed0).records())
        write_figures(first, args.study_figures)
        atomic_write_json(args.study_figures / "study.json", first)
    t0 = time.perf_counter()
    rows = [replicate(null, args.seed0 + i, args.bias) for i in range(args.reps)]
    res = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    secs = time.perf_counter() - t0
    ratio_p = res["sd_p"] / res["truth_sd_p"]
    ratio_o = res["sd_logit_obs"] / res["truth_sd_logit"]
    summary = {
        "design": design.__dict__, "reps": args.reps, "seconds": secs,
        "truth_mean_p": float(res["truth_mean_p"][0]), "truth_sd_p": float(res["truth_sd_p"][0]),
        "truth_sd_logit": float(res["truth_sd_logit"][0]),
        "coverage_pooled_p": float(res["covered"].mean()),
        "sd_p_ratio_median": float(np.median(ratio_p)),
        "sd_p_within_25pct": float(np.mean(np.abs(ratio_p - 1) <= 0.25)),
        "sd_logit_obs_ratio_median": float(np.median(ratio_o)),
        "sd_logit_obs_within_25pct": float(np.mean(np.abs(ratio_o - 1) <= 0.25)),
        "sd_logit_obs_zero": float(np.mean(res["sd_logit_obs"] == 0)),
        "reject_null_5pct": float(np.mean(res["p_value_null"] < 0.05)),
        "reject_null_5pct_binomial": float(np.mean(res["p_value_null_binomial"] < 0.05)),
        "reject_bias_5pct": float(np.mean(res["p_value_bias"] < 0.05)),
    }
    print(f"{args.reps} replications of {args.throwers} throwers x {args.tosses} tosses "
          f"({secs:.1f} s)")
    print(f"  truth: mean p {summary['truth_mean_p']:.5f}, between-thrower sd of p "
          f"{summary['truth_sd_p']:.5f} (logit {summary['truth_sd_logit']:.5f})")
    print(f"  pooled predicted p: 95% interval covers the truth in "
          f"{summary['coverage_pooled_p']:.0%}")
    print(f"  between-thrower sd of p (REML): median est/truth "
          f"{summary['sd_p_ratio_median']:.3f}, within 25% in {summary['sd_p_within_25pct']:.0%}")
    print(f"  between-thrower sd of the outcomes (logit-normal): median est/truth "
          f"{summary['sd_logit_obs_ratio_median']:.2f}, within 25% in "
          f"{summary['sd_logit_obs_within_25pct']:.0%} (estimate 0 in "
          f"{summary['sd_logit_obs_zero']:.0%})")
    print(f"  test, model holds: rejects at 5% in {summary['reject_null_5pct']:.0%} "
          f"(binomial variance: {summary['reject_null_5pct_binomial']:.0%})")
    print(f"  test, planted bias +{args.bias:g}: rejects at 5% in "
          f"{summary['reject_bias_5pct']:.0%}")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "study_sim.json").write_text(json.dumps(
            {**summary, "replications": rows}, indent=1, default=float))
        _figure(res, design, args.out / "study_sim.png")
        print(f"  wrote {args.out / 'study_sim.json'} and study_sim.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

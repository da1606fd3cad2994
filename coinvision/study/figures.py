"""The study's figures (PNG), drawn from ``study.json``'s content.

``study_forest.png``     by thrower: the mean predicted p with its 95% interval and the observed
                         same-side rate with its Clopper–Pearson interval; the pooled values;
                         reference lines (½, the paper's Table-1 mean 0.508, Bartoš et al.
                         2023's 0.508 [0.506, 0.509]).
``study_psi.png``        the ψ distributions (folded, min(ψ, π − ψ)) by thrower.
``study_p_curve.png``    p(ψ) (Theorem 2) with every toss on it: filled where it landed as it
                         started, open where not, grey where no outcome was recorded.
``study_calibration.png`` predicted against observed, by thrower (binomial intervals) and
                         pooled, with the diagonal.

Matplotlib's object-oriented API on an Agg canvas, imported here only (``--no-plots`` never
imports it). Every figure copes with missing data (no outcomes, one thrower): it draws what it
can and says what is not available.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from coinvision.physics.probability import p_same_side


def _fig(w: float, h: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def _references(ax: Any, study: dict[str, Any], *, vertical: bool) -> None:
    line = ax.axvline if vertical else ax.axhline
    span = ax.axvspan if vertical else ax.axhspan
    line(0.5, color="0.6", lw=0.8, ls=":")
    ref = study.get("references") or {}
    b = ref.get("bartos2023")
    if b:
        span(b["ci95"][0], b["ci95"][1], color="tab:green", alpha=0.15, lw=0)
        line(b["rate"], color="tab:green", lw=0.9, label="Bartoš et al. 2023 (observed)")
    t1 = ref.get("paper2007_table1")
    if t1:
        line(t1["mean"], color="tab:purple", lw=0.9, ls="--",
             label="DHM 2007 Table 1 mean p")


def forest(study: dict[str, Any], path: Path) -> None:
    """The forest plot by thrower (see the module docstring)."""
    throwers = study.get("throwers") or []
    rows = [*throwers, {"thrower": "pooled", **(study.get("pooled") or {})}]
    fig = _fig(9.0, max(2.6, 1.2 + 0.32 * len(rows)))
    ax = fig.add_subplot()
    for i, r in enumerate(rows):
        y = len(rows) - 1 - i
        pp, ob = r.get("p_predicted"), r.get("same_side_observed")
        if pp:
            ci = pp.get("ci95") or [pp["mean"], pp["mean"]]
            ax.errorbar(pp["mean"], y + 0.12, xerr=[[pp["mean"] - ci[0]], [ci[1] - pp["mean"]]],
                        fmt="s", color="tab:blue", ms=4, lw=1.2,
                        label="predicted p (mean, 95%)" if i == 0 else None)
        if ob:
            ci = ob["ci95"]
            ax.errorbar(ob["rate"], y - 0.12, xerr=[[ob["rate"] - ci[0]], [ci[1] - ob["rate"]]],
                        fmt="o", color="tab:orange", ms=4, lw=1.2,
                        label="observed same side (95%)" if i == 0 else None)
    _references(ax, study, vertical=True)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f"{r['thrower']} (n={r.get('n', (r.get('p_predicted') or {}).get('n', 0))})"
                        for r in reversed(rows)], fontsize=8)
    ax.set_xlabel("same-side probability")
    ax.set_title("By thrower: predicted from footage and observed")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=100, format="png")


def psi_distributions(study: dict[str, Any], path: Path) -> None:
    """ψ (folded) of each thrower's tosses."""
    per = study.get("per_toss") or []
    labels = [t["thrower"] for t in study.get("throwers") or []]
    data = [np.array([r["psi"] for r in per if r["thrower"] == lab and r["psi"] is not None])
            for lab in labels]
    data = [np.minimum(d, math.pi - d) for d in data]
    fig = _fig(7.0, 3.2)
    ax = fig.add_subplot()
    have = [i for i, d in enumerate(data) if d.size]
    if not have:
        ax.text(0.5, 0.5, "no psi estimates", ha="center", va="center", transform=ax.transAxes)
    else:
        ax.boxplot([data[i] for i in have], positions=[i for i in have], widths=0.5,
                   showfliers=False)
        rng = np.random.default_rng(0)
        for i in have:
            ax.plot(i + 0.12 * rng.standard_normal(data[i].size), data[i], ".", ms=3,
                    alpha=0.6, color="tab:blue")
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, rotation=90 if len(labels) > 12 else 0, fontsize=7)
    ax.axhline(math.pi / 2, color="0.6", lw=0.8, ls=":")
    ax.set_ylabel("psi folded, min(psi, pi - psi) (rad)")
    ax.set_title("psi by thrower")
    fig.tight_layout()
    fig.savefig(path, dpi=100, format="png")


def p_curve(study: dict[str, Any], path: Path) -> None:
    """p(ψ) with the tosses on it, marked by outcome."""
    per = [r for r in study.get("per_toss") or [] if r["psi"] is not None and r["p"] is not None]
    fig = _fig(6.0, 3.6)
    ax = fig.add_subplot()
    x = np.linspace(math.pi / 4 + 1e-6, math.pi / 2, 400)
    ax.plot(x, p_same_side(x), color="k", lw=1, label="p(psi), Theorem 2")
    if not per:
        ax.text(0.5, 0.5, "no tosses with psi and p", ha="center", va="center",
                transform=ax.transAxes)
    psi = np.array([min(r["psi"], math.pi - r["psi"]) for r in per])
    p = np.array([r["p"] for r in per])
    same = np.array([r["same_side"] if r["same_side"] is not None else np.nan for r in per])
    for sel, kw in ((same == 1, {"mfc": "tab:blue", "label": "landed as started"}),
                    (same == 0, {"mfc": "none", "label": "landed the other way"}),
                    (np.isnan(same), {"mfc": "0.7", "mec": "0.7", "label": "no outcome"})):
        if np.any(sel):
            ax.plot(psi[sel], p[sel], "o", ms=4, color="tab:blue", ls="none", **kw)
    _references(ax, study, vertical=False)
    if psi.size:  # zoom on the tosses (the curve rises to 1 at pi/4)
        lo = max(math.pi / 4, float(psi.min()) - 0.1)
        ax.set_xlim(lo, math.pi / 2 + 0.01)
        ax.set_ylim(0.495, max(float(p_same_side(lo)), float(p.max())) + 0.005)
    ax.set_xlabel("psi folded (rad)")
    ax.set_ylabel("p")
    ax.set_title("Tosses on p(psi)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100, format="png")


def calibration(study: dict[str, Any], path: Path) -> None:
    """Observed same-side rate against mean predicted p, per thrower and pooled."""
    fig = _fig(5.0, 4.2)
    ax = fig.add_subplot()
    pts = [(t["thrower"], t.get("p_predicted"), t.get("same_side_observed"))
           for t in study.get("throwers") or []]
    pooled = study.get("pooled") or {}
    pts.append(("pooled", pooled.get("p_predicted"), pooled.get("same_side_observed")))
    drawn = 0
    for name, pp, ob in pts:
        if not pp or not ob:
            continue
        lo, hi = ob["ci95"]
        big = name == "pooled"
        ax.errorbar(pp["mean"], ob["rate"], yerr=[[ob["rate"] - lo], [hi - ob["rate"]]],
                    fmt="D" if big else "o", ms=6 if big else 4,
                    color="tab:red" if big else "tab:blue", lw=1, alpha=1 if big else 0.7,
                    label="pooled" if big else None)
        drawn += 1
    if drawn == 0:
        ax.text(0.5, 0.5, "no thrower with both predictions and outcomes", ha="center",
                va="center", transform=ax.transAxes)
    lims = [0.3, 0.8]
    ax.plot(lims, lims, color="0.5", lw=0.8, ls="--", label="observed = predicted")
    ax.set_xlim(0.45, 0.65)
    ax.set_xlabel("mean predicted p")
    ax.set_ylabel("observed same-side rate")
    test = study.get("test")
    title = "Predicted against observed"
    if test and test.get("p_value") is not None and math.isfinite(test["p_value"]):
        title += f" (test p = {test['p_value']:.3g})"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100, format="png")


FIGURES = (("study_forest.png", forest, "Forest plot by thrower"),
           ("study_psi.png", psi_distributions, "psi distributions by thrower"),
           ("study_p_curve.png", p_curve, "Tosses on the p(psi) curve"),
           ("study_calibration.png", calibration, "Predicted against observed"))


def write_figures(study: dict[str, Any], out_dir: Path) -> list[tuple[str, str]]:
    """Draw every figure into ``out_dir`` (atomically); returns (filename, caption) pairs."""
    from coinvision.ioutil import atomic_path

    done = []
    for name, draw, caption in FIGURES:
        with atomic_path(out_dir / name) as tmp:
            draw(study, tmp)
        done.append((name, caption))
    return done

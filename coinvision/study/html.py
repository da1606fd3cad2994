"""``study.html``: the study's page (pure: a string from study.json's content)."""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from typing import Any

_CSS = ("body{font-family:sans-serif;max-width:1000px;margin:1em auto;padding:0 1em}"
        "table{border-collapse:collapse;font-size:90%}td,th{border:1px solid #ccc;"
        "padding:2px 6px;text-align:right}th{background:#eee}td:first-child{text-align:left}"
        "img{max-width:100%}.note{color:#855}")


def _e(x: Any) -> str:
    return html.escape(str(x))


def _f(x: Any, d: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, float):
        return f"{x:.{d}f}"
    return _e(x)


def _ci(ci: Any, d: int = 4) -> str:
    return f"[{_f(ci[0], d)}, {_f(ci[1], d)}]" if ci else "–"


def _pred(b: Any) -> str:
    return f"{_f(b['mean'])} {_ci(b.get('ci95'))}" if b else "–"


def _obs(b: Any) -> str:
    return f"{b['k']}/{b['n']} = {_f(b['rate'])} {_ci(b['ci95'])}" if b else "–"


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    h = "".join(f"<th>{_e(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def render_study_html(study: dict[str, Any], figures: Sequence[tuple[str, str]],
                      *, title: str = "study") -> str:
    """The page: pooled figures, the test, the between-thrower sd, per thrower, references,
    notes and exclusions, and the figures (``(filename, caption)`` pairs, linked)."""
    pooled = study.get("pooled") or {}
    t = study.get("test")
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>coinvision "
             f"study — {_e(title)}</title><style>{_CSS}</style></head><body>",
             f"<h1>Study: {_e(title)}</h1>",
             "<p>Predicted same-side probability p(ψ) from the footage (Diaconis, Holmes &amp; "
             "Montgomery 2007, Theorem 2) against the outcomes recorded in toss.json.</p>"]
    n = study.get("tosses") or {}
    parts.append(f"<p>{n.get('total', 0)} tosses: {n.get('predicted', 0)} with a prediction, "
                 f"{n.get('with_outcome', 0)} with an outcome, {n.get('both', 0)} with both, "
                 f"{n.get('excluded', 0)} excluded from the predictions.</p>")
    parts.append("<h2>Pooled</h2>" + _table(
        ["", "value"],
        [["predicted p (mean, 95% cluster-robust)", _pred(pooled.get("p_predicted"))],
         ["observed same side (Clopper–Pearson)", _obs(pooled.get("same_side_observed"))]]))
    if t:
        parts.append("<h2>Test: predicted against observed</h2>" + _table(
            ["n", "observed", "expected", "difference [95%]", "z", "p-value",
             "p-value (binomial)", "heterogeneity χ² (df), p"],
            [[str(t["n"]), _f(t["observed"], 0), _f(t["expected"], 1),
              f"{_f(t['difference'])} {_ci(t.get('difference_ci95'))}", _f(t["z"], 2),
              _f(t["p_value"], 3), _f(t["p_value_binomial"], 3),
              f"{_f(t['heterogeneity_chi2'], 1)} ({t['heterogeneity_df']}), "
              f"{_f(t['heterogeneity_p'], 3)}"]]))
    b = study.get("between_thrower_sd") or {}
    rows = []
    for key, what in (("predicted", "predicted p"), ("observed", "outcomes (logit scale)")):
        r = b.get(key)
        if r:
            rows.append([what, _e(r["model"]), _f(r["sd"]), _ci(r.get("sd_ci95")),
                         _f(r["sd_rate"]), _f(r["lr_test_p"], 3)])
    if rows:
        parts.append("<h2>Between-thrower variation (random effects)</h2>" + _table(
            ["of", "model", "sd", "95% (profile)", "sd, probability scale", "LR test sd = 0"],
            rows))
    rows = []
    for th in study.get("throwers") or []:
        psi = th.get("psi_folded") or {}
        rows.append([_e(th["thrower"]), str(th["n"]),
                     f"{_f(psi.get('median'))} ({_f(psi.get('sd'), 3)})" if psi else "–",
                     _pred(th.get("p_predicted")), _obs(th.get("same_side_observed"))])
    parts.append("<h2>By thrower</h2>" + _table(
        ["thrower", "tosses", "ψ folded: median (sd)", "predicted p [95%]",
         "observed same side [95%]"], rows))
    for name, caption in figures:
        parts.append(f"<figure><img src='{_e(name)}' alt='{_e(caption)}'>"
                     f"<figcaption>{_e(caption)}</figcaption></figure>")
    refs = study.get("references") or {}
    items = []
    for r in refs.values():
        figs = ", ".join(f"{k} {v}" for k, v in r.items() if k not in ("what", "citation"))
        items.append(f"<li>{_e(r.get('what'))}: {_e(figs)} — {_e(r.get('citation'))}</li>")
    parts.append("<h2>References</h2><ul>" + "".join(items) + "</ul>")
    if study.get("notes"):
        parts.append("<h2>Notes</h2><ul>" + "".join(
            f"<li class='note'>{_e(x)}</li>" for x in study["notes"]) + "</ul>")
    if study.get("excluded"):
        parts.append("<h2>Excluded from the predictions</h2>" + _table(
            ["toss", "status", "reason"],
            [[_e(x["toss"]), _e(x["status"]), _e(x["reason"])] for x in study["excluded"]]))
    parts.append("<p><a href='study.json'>study.json</a> · <a href='tosses.csv'>tosses.csv</a>"
                 "</p></body></html>\n")
    return "\n".join(parts)

"""The single-toss ``report.html``: the headline, the estimates, the figures and the frames table.

Layout choice: the figures' PNGs sit *beside* ``report.html`` (in the same output directory, as
:func:`coinvision.report.figures.write_figures` writes them) and are linked by relative file
names, as are ``summary.json`` and ``frames.csv``; so the directory can be moved or archived as a
whole and the HTML stays small. Plain HTML with one embedded ``<style>`` block, no JavaScript,
no external resources; every piece of text taken from the data is escaped (``html.escape``).

Sections: title (the toss name); headline (ψ with its 95 % interval, p with its interval,
p(ψ, φ), ω_N, frames used / total, the ψ method, the calibration verdict, warnings highlighted);
the estimates table (plane fit, precession-model fit, Berry phase, their agreement); the sign
resolution; each figure with its caption; a collapsed per-frame table; links to the files.

This module does not import matplotlib.
"""

from __future__ import annotations

import html
import json
import logging
import math
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from coinvision.ioutil import atomic_write_text
from coinvision.report.data import ReportData, finite_or_none, interval_or_none

if TYPE_CHECKING:  # pragma: no cover - typing only
    from coinvision.report.figures import Figure

__all__ = ["render_html", "write_html"]

logger = logging.getLogger(__name__)

NA = "n/a"

_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 0 auto;
       max-width: 1000px; padding: 1em 1.5em 3em; color: #1b1f24; line-height: 1.45; }
h1 { font-size: 1.6em; margin-bottom: 0.1em; }
h2 { font-size: 1.2em; margin-top: 1.8em; border-bottom: 1px solid #d0d7de; }
.sub { color: #57606a; margin-top: 0; }
.headline { display: grid; grid-template-columns: max-content 1fr; gap: 0.25em 1.2em;
            background: #f6f8fa; border: 1px solid #d0d7de; border-radius: 6px;
            padding: 0.8em 1.2em; }
.headline .k { color: #57606a; }
.headline .v { font-variant-numeric: tabular-nums; }
.big { font-size: 1.25em; font-weight: 600; }
.ok { color: #1a7f37; font-weight: 600; }
.bad { color: #b42318; font-weight: 600; }
.warnings { background: #fff8c5; border: 1px solid #d4a72c; border-radius: 6px;
            padding: 0.5em 1.2em; margin: 1em 0; }
.warnings h3 { margin: 0.2em 0; font-size: 1em; color: #7d4e00; }
.nowarn { color: #57606a; }
table { border-collapse: collapse; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #d0d7de; padding: 0.2em 0.6em; text-align: right; }
th { background: #f6f8fa; }
td.l, th.l { text-align: left; }
tr.chosen td { background: #ddf4ff; font-weight: 600; }
tr.unused td { color: #8c959f; }
figure { margin: 1.2em 0; }
figure img { max-width: 100%; border: 1px solid #d0d7de; }
figcaption { color: #424a53; font-size: 0.92em; margin-top: 0.3em; }
details { margin-top: 0.8em; }
details table { font-size: 0.8em; }
summary { cursor: pointer; font-weight: 600; }
footer { margin-top: 2.5em; color: #57606a; font-size: 0.85em; }
"""


# ---------------------------------------------------------------------------------------------
# Formatting (tolerant of missing and odd values)
# ---------------------------------------------------------------------------------------------


def _e(x: Any) -> str:
    """Escape any value for HTML text and attributes."""
    return html.escape(str(x), quote=True)




def _fmt(x: Any, digits: int = 4) -> str:
    f = finite_or_none(x)
    return NA if f is None else f"{f:.{digits}f}"


def _fmt_angle(x: Any) -> str:
    f = finite_or_none(x)
    return NA if f is None else f"{f:.4f} rad ({math.degrees(f):.2f}°)"


def _fmt_ci(ci: Any, digits: int = 4) -> str:
    p = interval_or_none(ci)
    return NA if p is None else f"[{p[0]:.{digits}f}, {p[1]:.{digits}f}]"


def _estimate(v: Any) -> tuple[float | None, tuple[float, float] | None, str]:
    """(value, 95 % interval, note) of a ``psi_*`` summary entry: a number, None or a dict."""
    if isinstance(v, dict):
        value = next((finite_or_none(v[k]) for k in ("psi", "value", "estimate") if k in v), None)
        ci = next((interval_or_none(v[k]) for k in ("ci95", "psi_ci95", "interval") if k in v),
                  None)
        note = v.get("note") or v.get("reason") or v.get("why") or ""
        return value, ci, str(note)
    return finite_or_none(v), None, ""


def _warnings(x: Any) -> list[str]:
    if x is None:
        return []
    if isinstance(x, str):
        return [x] if x.strip() else []
    if isinstance(x, dict):
        return [f"{k}: {v}" for k, v in x.items()]
    try:
        return [str(w) for w in x if str(w).strip()]
    except TypeError:
        return [str(x)]


def _short(v: Any, limit: int = 160) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, str | int | bool) or v is None:
        s = str(v)
    else:
        try:
            s = json.dumps(v, default=str)
        except (TypeError, ValueError):
            s = str(v)
    return s if len(s) <= limit else s[: limit - 1] + "…"


def _kv_table(d: dict[str, Any]) -> str:
    rows = "".join(f"<tr><th class='l'>{_e(k)}</th><td class='l'>{_e(_short(v))}</td></tr>"
                   for k, v in d.items())
    return f"<table>{rows}</table>"


# ---------------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------------


def _calibration(cal: Any) -> tuple[str, bool | None]:
    """(verdict text, ok) from summary['calibration'] of any shape."""
    if cal is None:
        return NA, None
    if isinstance(cal, dict):
        ok = cal.get("ok")
        ok = bool(ok) if isinstance(ok, bool | np.bool_) else None
        return str(cal.get("verdict", NA)), ok
    return str(cal), None


def _headline(s: dict[str, Any]) -> str:
    psi, psi_ci = s.get("psi"), s.get("psi_ci95")
    folded = finite_or_none(s.get("psi_folded"))
    verdict, ok = _calibration(s.get("calibration"))
    cls = {True: "ok", False: "bad", None: ""}[ok]
    badge = {True: "OK — ", False: "NOT OK — ", None: ""}[ok]
    om = finite_or_none(s.get("omega_n_rev_s"))
    rows = [
        ("ψ (precession angle)", f"<span class='big'>{_e(_fmt_angle(psi))}</span>"
         f" &nbsp;95% interval {_e(_fmt_ci(psi_ci))} rad"
         + (f" &nbsp;(folded min(ψ, π−ψ) = {_e(_fmt(folded))})" if folded is not None else "")),
        ("p (lands as started)", f"<span class='big'>{_e(_fmt(s.get('p')))}</span>"
         f" &nbsp;95% interval {_e(_fmt_ci(s.get('p_ci95')))}"),
        ("p(ψ, φ) (this start)", _e(_fmt(s.get("p_psi_phi")))
         + (f" &nbsp;with φ = {_e(_fmt_angle(s.get('phi')))}"
            if finite_or_none(s.get("phi")) is not None else "")),
        ("ω_N (spin)", _e(NA if om is None else f"{om:.2f} rev/s")),
        ("frames used / total", f"{_e(s.get('frames_used', NA))} / "
         f"{_e(s.get('frames_total', NA))}"
         + (f" &nbsp;at {_e(_fmt(s.get('fps'), 1))} fps" if finite_or_none(s.get("fps")) else "")),
        ("ψ method", _e(s.get("psi_method", NA))),
        ("calibration", f"<span class='{cls}'>{_e(badge)}{_e(verdict)}</span>"),
    ]
    body = "".join(f"<div class='k'>{k}</div><div class='v'>{v}</div>" for k, v in rows)
    return f"<div class='headline'>{body}</div>"


def _warnings_block(s: dict[str, Any]) -> str:
    ws = _warnings(s.get("warnings"))
    if not ws:
        return "<p class='nowarn'>No warnings.</p>"
    items = "".join(f"<li>{_e(w)}</li>" for w in ws)
    return (f"<div class='warnings'><h3>⚠ {len(ws)} warning{'s' if len(ws) != 1 else ''}"
            f"</h3><ul>{items}</ul></div>")


def _estimates(s: dict[str, Any]) -> str:
    names = (("psi_plane", "plane fit (§5.2)", "plane"),
             ("psi_model", "precession-model fit of N(t)", "model"),
             ("psi_berry", "Berry phase (Theorem 4, marker)", "berry"))
    method = str(s.get("psi_method", "")).lower()
    rows, values = [], []
    for key, label, short in names:
        val, ci, note = _estimate(s.get(key))
        if ci is None:  # summary.json keeps each estimate's interval beside it: psi_*_ci95
            ci = interval_or_none(s.get(f"{key}_ci95"))
        if val is not None:
            values.append(val)
        if val is None and not note:
            note = "not available"
        chosen = bool(method) and (short in method or key in method)
        rows.append(
            f"<tr{' class=chosen' if chosen else ''}><td class='l'>{_e(key)}</td>"
            f"<td class='l'>{_e(label)}{' (reported)' if chosen else ''}</td>"
            f"<td>{_e(_fmt(val))}</td>"
            f"<td>{_e(NA if val is None else f'{math.degrees(val):.2f}')}</td>"
            f"<td>{_e(_fmt_ci(ci) if ci else '')}</td><td class='l'>{_e(note)}</td></tr>")
    head = ("<tr><th class='l'>key</th><th class='l'>method</th><th>ψ (rad)</th><th>ψ (°)</th>"
            "<th>95% interval</th><th class='l'>note</th></tr>")
    agreement = next((s[k] for k in ("agreement", "psi_agreement") if s.get(k) is not None),
                     None)
    if isinstance(agreement, dict) and agreement.get("text"):
        agreement = agreement["text"]
    if agreement is not None:
        agr = f"<p><b>Agreement:</b> {_e(_short(agreement, 400))}</p>"
    elif len(values) >= 2:
        agr = (f"<p><b>Agreement:</b> the {len(values)} available estimates span "
               f"{_e(f'{max(values) - min(values):.4f}')} rad (computed by the report).</p>")
    else:
        agr = "<p><b>Agreement:</b> only one estimate available.</p>" if values else ""
    return f"<table>{head}{''.join(rows)}</table>{agr}"


#: Lemma-1 candidate index → (σ₁, σ₂) signs (tilt, face), as frames.csv's ``candidate``.
_CANDIDATE_SIGNS = ("(+,+)", "(−,+)", "(+,−)", "(−,−)")
#: Strip colours: the four candidates (heads toward the camera: blues; tails: oranges),
#: a frame with candidates that sign resolution dropped, a frame without candidates.
_CANDIDATE_COLOURS = ("#1f5fa8", "#6fa8dc", "#c55a11", "#f4b183")
_DROPPED, _NO_CANDIDATE = "#8c959f", "#eaeef2"


def _int_list(x: Any) -> list[int] | None:
    if not isinstance(x, list | tuple):
        return None
    try:
        return [int(v) for v in x]
    except (TypeError, ValueError):
        return None


def _sign_strip(frames: list[int], chosen: list[int], kept: list[bool]) -> str:
    """An inline SVG: one cell per frame in time order, coloured by the chosen candidate,
    grey where the frame was dropped, pale where it had no candidates."""
    n = len(frames)
    w = max(2.0, min(8.0, 800.0 / max(n, 1)))
    cells = []
    for i, (f, c, k) in enumerate(zip(frames, chosen, kept)):
        if k and 0 <= c < 4:
            colour, what = _CANDIDATE_COLOURS[c], f"candidate {c} {_CANDIDATE_SIGNS[c]}"
        elif c >= 0:
            colour, what = _DROPPED, f"candidate {c} {_CANDIDATE_SIGNS[c % 4]}, dropped"
        else:
            colour, what = _NO_CANDIDATE, "no candidates"
        cells.append(f"<rect x='{i * w:.2f}' y='0' width='{w:.2f}' height='18' "
                     f"fill='{colour}'><title>frame {f}: {_e(what)}</title></rect>")
    legend = " &nbsp; ".join(
        f"<span style='display:inline-block;width:0.8em;height:0.8em;background:{col};"
        f"border:1px solid #8c959f;vertical-align:middle'></span> {_e(lab)}" for col, lab in
        [*zip(_CANDIDATE_COLOURS, (f"{c} {_CANDIDATE_SIGNS[c]}" for c in range(4))),
         (_DROPPED, "dropped"), (_NO_CANDIDATE, "no candidates")])
    return (f"<svg role='img' aria-label='chosen candidate per frame' width='{n * w:.0f}' "
            f"height='18' style='border:1px solid #d0d7de'>{''.join(cells)}</svg>"
            f"<p class='sub'>frame {frames[0]} … {frames[-1]}, left to right; candidate "
            f"(σ₁, σ₂) = (tilt, face; + face = heads toward the camera). {legend}</p>")


def _sign_resolution(s: dict[str, Any]) -> str:
    """The sign resolution in words and a strip of the chosen candidates (the per-frame
    lists themselves stay in summary.json)."""
    sr = s.get("sign_resolution")
    if sr is None:
        return f"<p>{NA}</p>"
    if not isinstance(sr, dict):
        return f"<p>{_e(_short(sr, 1000))}</p>"
    counts = sr.get("counts") if isinstance(sr.get("counts"), dict) else {}
    frames, chosen = _int_list(sr.get("frames")), _int_list(sr.get("chosen"))
    kept_raw = sr.get("kept")
    kept = [bool(v) for v in kept_raw] if isinstance(kept_raw, list | tuple) else None
    parts = [f"Method <b>{_e(sr.get('method', NA))}</b>"]
    if counts:
        words = {"frames_in": "frames in", "with_candidates": "with candidates",
                 "kept": "kept (their normals enter the estimates)"}
        parts.append(", ".join(f"{_e(_short(v))} {_e(words.get(k, k))}"
                               for k, v in counts.items()))
    unresolved = _int_list(sr.get("unresolved"))
    if unresolved is not None:
        parts.append(f"{len(unresolved)} unresolved" + (
            f" (frames {_e(_short(unresolved, 80))})" if unresolved else ""))
    text = "<p>" + "; ".join(parts) + ".</p>"
    if frames and chosen and kept and len(frames) == len(chosen) == len(kept):
        use = [c for c, k in zip(chosen, kept) if k and 0 <= c < 4]
        tally = ", ".join(f"{_CANDIDATE_SIGNS[c]} {use.count(c)}" for c in range(4)
                          if use.count(c))
        if tally:
            text += f"<p>Chosen candidates of the kept frames: {_e(tally)}.</p>"
        text += _sign_strip(frames, chosen, kept)
    other = {k: v for k, v in sr.items()
             if k not in ("method", "counts", "frames", "chosen", "kept", "unresolved")}
    if other:
        text += _kv_table(other)
    return text + ("<p class='sub'>The per-frame lists (<code>frames</code>, "
                   "<code>chosen</code>, <code>kept</code>) are in summary.json.</p>")


def _figures(figures: Iterable[Figure]) -> str:
    parts = []
    for f in figures:
        parts.append(
            f"<figure id='fig-{_e(f.key)}'><h3>{_e(f.title)}</h3>"
            f"<a href='{_e(f.filename)}'><img src='{_e(f.filename)}' alt='{_e(f.title)}'></a>"
            f"<figcaption>{_e(f.caption)}</figcaption></figure>")
    return "".join(parts) if parts else "<p>Figures not available (run without --no-plots).</p>"


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, float | np.floating):
        return "" if not math.isfinite(float(v)) else f"{float(v):.5g}"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, str):
        return v
    try:
        return ", ".join(sorted(str(x) for x in v))
    except TypeError:
        return str(v)


def _is_used(v: Any) -> bool:
    if isinstance(v, str):
        return v.strip().lower() in ("true", "1", "yes", "t")
    try:
        return bool(v) and not (isinstance(v, float) and math.isnan(v))
    except (TypeError, ValueError):
        return False


def _frames_table(df: pd.DataFrame | None) -> str:
    if df is None or len(df) == 0:
        return "<p>No per-frame data.</p>"
    cols = [str(c) for c in df.columns]
    head = "".join(f"<th>{_e(c)}</th>" for c in cols)
    used = df["used"].tolist() if "used" in df.columns else [True] * len(df)
    body = []
    for u, rec in zip(used, df.itertuples(index=False, name=None)):
        cls = "" if _is_used(u) else " class=unused"
        body.append(f"<tr{cls}>" + "".join(f"<td>{_e(_cell(v))}</td>" for v in rec) + "</tr>")
    n_used = sum(_is_used(u) for u in used)
    return (f"<details><summary>Per-frame measurements ({len(df)} frames, {n_used} used)"
            f"</summary><table><tr>{head}</tr>{''.join(body)}</table></details>")


# ---------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------


def render_html(data: ReportData, figures: Iterable[Figure], *,
                summary_href: str = "summary.json", frames_href: str = "frames.csv") -> str:
    """The report as an HTML string (pure: no file access).

    Parameters
    ----------
    data : ReportData
        The toss's analysis (``summary`` with docs/contract.md keys; tolerant of missing keys).
    figures : iterable of Figure
        The figures to show, in order; their ``filename`` is used as a relative link.
    summary_href, frames_href : str
        Relative links to the toss's ``summary.json`` and ``frames.csv``.

    Returns
    -------
    str
        A complete HTML5 document.
    """
    s = dict(data.summary or {})
    toss = str(s.get("toss") or "toss")
    figs = list(figures)
    meta = {k: s[k] for k in ("source", "pipeline", "version") if s.get(k) is not None}
    footer = " · ".join(f"{_e(k)}: {_e(_short(v))}" for k, v in meta.items())
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>coinvision — {_e(toss)}</title><style>{_CSS}</style></head><body>\n"
        f"<h1>{_e(toss)}</h1>"
        f"<p class='sub'>Precession angle ψ of a tossed coin and the chance p(ψ) it lands as it "
        f"started (Diaconis, Holmes &amp; Montgomery 2007). Source: "
        f"{_e(s.get('source', NA))}</p>\n"
        f"<h2>Headline</h2>{_headline(s)}{_warnings_block(s)}\n"
        f"<h2>Estimates of ψ</h2>{_estimates(s)}\n"
        f"<h2>Sign resolution</h2>{_sign_resolution(s)}\n"
        f"<h2>Figures</h2>{_figures(figs)}\n"
        f"<h2>Frames</h2>{_frames_table(data.frames)}\n"
        f"<h2>Files</h2><ul><li><a href='{_e(summary_href)}'>{_e(summary_href)}</a> — the "
        f"summary, every estimate and its interval</li>"
        f"<li><a href='{_e(frames_href)}'>{_e(frames_href)}</a>"
        " — one row per frame</li>"
        + "".join(f"<li><a href='{_e(f.filename)}'>{_e(f.filename)}</a></li>" for f in figs)
        + f"</ul>\n<footer>{footer}</footer>\n</body></html>\n"
    )


def write_html(data: ReportData, figures: list[Figure], out_path: Path) -> None:
    """Write ``report.html`` atomically.

    The figures' PNGs are expected beside ``out_path`` (their ``filename`` is linked
    relatively), as are ``summary.json`` and ``frames.csv``.

    Parameters
    ----------
    data : ReportData
        The toss's analysis.
    figures : list of Figure
        From :func:`coinvision.report.figures.write_figures` (empty with ``--no-plots``).
    out_path : pathlib.Path
        The HTML file to write.
    """
    out_path = Path(out_path)
    missing = [f.filename for f in figures if not (out_path.parent / f.filename).exists()]
    if missing:
        logger.warning("report.html links figures that are not beside it: %s",
                       ", ".join(missing))
    atomic_write_text(out_path, render_html(data, figures))
    logger.debug("wrote %s", out_path)

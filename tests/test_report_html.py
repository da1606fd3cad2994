"""report.html: structure, headline numbers, escaping, figures and links, missing data."""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_figures_synth import make_report_data

from coinvision.report.data import ReportData
from coinvision.report.figures import Figure, write_figures
from coinvision.report.html import render_html, write_html

VOID = {"meta", "img", "br", "hr", "link", "input", "wbr", "col", "source"}


class _Doc(HTMLParser):
    """Collects tags, attributes and text, and checks that non-void tags nest properly."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []
        self.in_style = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))
        if tag not in VOID:
            self.stack.append(tag)
        self.in_style = tag == "style"

    def handle_endtag(self, tag: str) -> None:
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unexpected </{tag}> (open: {self.stack[-3:]})")
        else:
            self.stack.pop()
        self.in_style = False

    def handle_data(self, data: str) -> None:
        if not self.in_style:
            self.text.append(data)

    @property
    def plain(self) -> str:
        return " ".join(" ".join(self.text).split())

    def attrs(self, tag: str, name: str) -> list[str]:
        return [a[name] for t, a in self.tags if t == tag and a.get(name) is not None]


def _parse(text: str) -> _Doc:
    d = _Doc()
    d.feed(text)
    d.close()
    assert not d.errors, d.errors[:5]
    assert not d.stack, d.stack
    return d


def _fake_figures(out: Path) -> list[Figure]:
    png = b"\x89PNG\r\n\x1a\n"  # enough for a link target; real PNGs are tested end to end
    figs = []
    for key in ("montage", "sphere", "tau", "p_psi", "calibration"):
        (out / f"fig_{key}.png").write_bytes(png)
        figs.append(Figure(key, f"Title of {key} <b>", f"Caption of {key} & more",
                           f"fig_{key}.png"))
    return figs


@pytest.fixture(scope="module")
def data() -> ReportData:
    return make_report_data(n_frames=40)


def test_end_to_end_with_real_figures(tmp_path: Path) -> None:
    data = make_report_data(n_frames=30)
    figs = write_figures(data, tmp_path, dpi=40)
    write_html(data, figs, tmp_path / "report.html")
    doc = _parse((tmp_path / "report.html").read_text(encoding="utf-8"))
    srcs = doc.attrs("img", "src")
    assert sorted(srcs) == sorted(f.filename for f in figs)
    for s in srcs:  # relative links to files beside the report
        assert not Path(s).is_absolute() and (tmp_path / s).is_file()
    for f in figs:
        assert " ".join(f.caption.split()) in doc.plain
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_headline_numbers(data: ReportData, tmp_path: Path) -> None:
    figs = _fake_figures(tmp_path)
    write_html(data, figs, tmp_path / "report.html")
    doc = _parse((tmp_path / "report.html").read_text(encoding="utf-8"))
    s = data.summary
    text = doc.plain
    psi_lo, psi_hi = s["psi_ci95"]
    assert f"{s['psi']:.4f} rad ({math.degrees(s['psi']):.2f}°)" in text
    assert f"[{psi_lo:.4f}, {psi_hi:.4f}]" in text
    assert f"{s['p']:.4f}" in text and "[{:.4f}, {:.4f}]".format(*s["p_ci95"]) in text
    assert f"{s['p_psi_phi']:.4f}" in text
    assert f"{s['omega_n_rev_s']:.2f} rev/s" in text
    assert f"{s['frames_used']} / {s['frames_total']}" in text
    assert s["calibration"]["verdict"] in text and "OK" in text
    assert "model" in text  # psi_method
    for w in s["warnings"]:
        assert w in text
    # links to the data files and every figure
    hrefs = doc.attrs("a", "href")
    assert "summary.json" in hrefs and "frames.csv" in hrefs
    assert {f.filename for f in figs} <= set(hrefs)
    assert [a.get("id") for t, a in doc.tags if t == "figure"] == [f"fig-{f.key}" for f in figs]


def test_everything_is_escaped(data: ReportData) -> None:
    figs = [Figure("k<1>", "T <script>alert(1)</script>", "C <i>x</i> & y", "a'b.png")]
    out = render_html(data, figs)
    assert "<script" not in out.lower()
    assert "<i>x</i>" not in out and "C &lt;i&gt;x&lt;/i&gt; &amp; y" in out
    assert "synthetic&lt;toss&gt;&amp;1" in out and "synthetic<toss>" not in out
    assert "&lt;dropped&gt;" in out and "<dropped>" not in out
    doc = _parse(out)
    assert doc.attrs("img", "src") == ["a'b.png"]
    assert "synthetic<toss>&1" in doc.plain  # decoded back to the original text


def test_no_script_no_external_resources(data: ReportData) -> None:
    doc = _parse(render_html(data, []))
    assert not [t for t, _ in doc.tags if t in ("script", "iframe", "object", "link")]
    for url in doc.attrs("a", "href") + doc.attrs("img", "src"):
        assert "://" not in url and not url.startswith("//")


def test_estimates_table_and_agreement(data: ReportData) -> None:
    summary = {**data.summary, "psi_method": "plane",
               "psi_plane": {"psi": 1.2011, "ci95": [1.19, 1.21]},
               "psi_model": 1.2003, "psi_berry": None}
    doc = _parse(render_html(replace(data, summary=summary), []))
    text = doc.plain
    assert "1.2011" in text and "[1.1900, 1.2100]" in text and "1.2003" in text
    assert "(reported)" in text
    assert "0.0008 rad" in text  # span of the two available estimates
    agreed = _parse(render_html(replace(data, summary={**summary, "agreement": "within 0.001"}),
                                []))
    assert "within 0.001" in agreed.plain
    as_dict = {**summary, "agreement": {"text": "plane and model agree", "model_minus_plane": 1}}
    text = _parse(render_html(replace(data, summary=as_dict), [])).plain
    assert "plane and model agree" in text and "model_minus_plane" not in text


def test_frames_table_collapsed(data: ReportData) -> None:
    out = render_html(data, [])
    doc = _parse(out)
    start = out.index("<details>")
    details = out[start:out.index("</details>", start)]
    n_rows = details.count("<tr")
    assert n_rows == len(data.frames) + 1
    assert details.count("class=unused") == int((~data.frames["used"]).sum())
    assert all(c in doc.plain for c in ("rim_theta", "inner_a", "nz"))


@pytest.mark.parametrize("summary", [{}, {"psi": None, "calibration": "plain verdict",
                                          "warnings": "one warning as a string",
                                          "psi_ci95": [None, 2.0], "p": float("nan")}])
def test_missing_data(summary: dict, tmp_path: Path) -> None:
    data = ReportData(summary=summary, frames=pd.DataFrame(), t=np.zeros(0),
                      raw_normals=np.zeros((0, 3)), normals=np.zeros((0, 3)))
    write_html(data, [], tmp_path / "report.html")
    doc = _parse((tmp_path / "report.html").read_text(encoding="utf-8"))
    text = doc.plain
    assert "n/a" in text and "No per-frame data" in text and "Figures not available" in text
    if summary:
        assert "plain verdict" in text and "one warning as a string" in text
    else:
        assert "No warnings." in text


def test_missing_figure_file_is_logged(data: ReportData, tmp_path: Path,
                                       caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    write_html(data, [Figure("tau", "t", "c", "fig_absent.png")], tmp_path / "report.html")
    assert any("fig_absent.png" in r.getMessage() for r in caplog.records)
    assert (tmp_path / "report.html").is_file()


def _table_after(out: str, heading: str) -> list[list[str]]:
    """The rows (cell texts) of the first <table> after ``<h2>heading</h2>``."""
    part = out[out.index(f"<h2>{heading}</h2>"):]
    part = part[:part.index("</table>") + len("</table>")]

    class _Cells(HTMLParser):
        def __init__(self) -> None:
            super().__init__(convert_charrefs=True)
            self.rows: list[list[str]] = []
            self.cell: list[str] | None = None

        def handle_starttag(self, tag: str, attrs: object) -> None:
            if tag == "tr":
                self.rows.append([])
            elif tag in ("td", "th"):
                self.cell = []

        def handle_endtag(self, tag: str) -> None:
            if tag in ("td", "th") and self.cell is not None:
                self.rows[-1].append("".join(self.cell).strip())
                self.cell = None

        def handle_data(self, data: str) -> None:
            if self.cell is not None:
                self.cell.append(data)

    p = _Cells()
    p.feed(part)
    return p.rows


def test_real_report_fills_every_cell_the_summary_can(tmp_path: Path) -> None:
    """On a real analysis: every estimate's value and 95 % interval that summary.json holds
    is in its cell, and the sign resolution is words and a strip, not raw lists."""
    import json

    from test_report_cli import _render

    from coinvision.cli import main

    toss = _render(tmp_path / "toss_h", n_frames=40)
    out = tmp_path / "out"
    assert main([str(toss), "--out", str(out), "-q"]) == 0
    s = json.loads((out / "summary.json").read_text())
    page = (out / "report.html").read_text(encoding="utf-8")
    _parse(page)  # well formed
    head, *rows = _table_after(page, "Estimates of ψ")
    col = {name: i for i, name in enumerate(head)}
    by_key = {r[0]: r for r in rows}
    filled = 0
    for key in ("psi_plane", "psi_model", "psi_berry"):
        row = by_key[key]
        if s.get(key) is not None:
            assert row[col["ψ (rad)"]] == f"{s[key]:.4f}", key
        ci = s.get(f"{key}_ci95")
        if ci is not None:
            assert row[col["95% interval"]] == f"[{ci[0]:.4f}, {ci[1]:.4f}]", key
            filled += 1
        else:
            assert row[col["95% interval"]] in ("", "n/a"), key
    assert filled >= 2  # this toss has a marker: all three estimates carry intervals
    sr = page[page.index("<h2>Sign resolution</h2>"):page.index("<h2>Figures</h2>")]
    sign = s["sign_resolution"]
    assert f"Method <b>{sign['method']}</b>" in sr
    assert f"{sign['counts']['kept']} kept" in sr
    assert sr.count("<rect ") == len(sign["frames"])  # one strip cell per frame
    assert str(sign["chosen"][:6])[1:-1] not in sr and "[True" not in sr  # no raw lists

"""Cost of the single-toss report's figures and report.html (target: ≲ 1.5 s a toss).

Builds the synthetic ReportData of the report tests (``tests/test_figures_synth.py``: a coin
precessing at 38 rev/s on a parabola, 160×128 px frames rasterised from the 3-D disk) for a
few clip lengths, and prints, measured in this run:

- the cold import of matplotlib's Agg canvas + mplot3d (a fresh interpreter, best of 3),
- per figure, draw and savefig seconds at dpi 110 (median over repeats, one reused Figure),
- write_figures + write_html end to end (median), and the PNG sizes.

Usage: ``python benchmarks/bench_report_figures.py [--frames 60 150] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_figures_synth import make_report_data

from coinvision.report import figures as F
from coinvision.report.html import write_html


def cold_import_seconds() -> float:
    code = ("import time; t = time.perf_counter(); "
            "import matplotlib.figure, matplotlib.backends.backend_agg, mpl_toolkits.mplot3d; "
            "print(time.perf_counter() - t)")
    runs = [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 check=True).stdout) for _ in range(3)]
    return min(runs)


def per_figure(data, repeats: int, dpi: int) -> dict[str, tuple[float, float]]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure()
    FigureCanvasAgg(fig)
    out: dict[str, tuple[list[float], list[float]]] = {k: ([], []) for k, *_ in F.FIGURE_SPECS}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            for key, _title, filename, draw in F.FIGURE_SPECS:
                fig.clear()
                fig.set_layout_engine(None)
                t0 = time.perf_counter()
                draw(fig, data)
                t1 = time.perf_counter()
                fig.savefig(Path(tmp) / filename, format="png", dpi=dpi)
                t2 = time.perf_counter()
                out[key][0].append(t1 - t0)
                out[key][1].append(t2 - t1)
    return {k: (statistics.median(a), statistics.median(b)) for k, (a, b) in out.items()}


def end_to_end(data, repeats: int, dpi: int) -> tuple[float, dict[str, int]]:
    times, sizes = [], {}
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            figs = F.write_figures(data, Path(tmp), dpi=dpi)
            write_html(data, figs, Path(tmp) / "report.html")
            times.append(time.perf_counter() - t0)
            sizes = {f.filename: (Path(tmp) / f.filename).stat().st_size for f in figs}
            sizes["report.html"] = (Path(tmp) / "report.html").stat().st_size
    return statistics.median(times), sizes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[60, 150])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dpi", type=int, default=110)
    args = ap.parse_args()
    print(f"cold import of matplotlib (Agg + mplot3d): {cold_import_seconds():.3f} s")
    F.write_figures(make_report_data(n_frames=20), Path(tempfile.mkdtemp()), dpi=30)  # warm-up
    for n in args.frames:
        data = make_report_data(n_frames=n)
        print(f"\n{n} frames, dpi {args.dpi}: median of {args.repeats}")
        total_draw = total_save = 0.0
        for key, (d, s) in per_figure(data, args.repeats, args.dpi).items():
            print(f"  {key:12s} draw {d:.3f} s  save {s:.3f} s")
            total_draw += d
            total_save += s
        print(f"  {'sum':12s} draw {total_draw:.3f} s  save {total_save:.3f} s  "
              f"= {total_draw + total_save:.3f} s")
        t, sizes = end_to_end(data, args.repeats, args.dpi)
        print(f"  write_figures + write_html: {t:.3f} s;  sizes (kB): "
              + ", ".join(f"{k} {v / 1e3:.0f}" for k, v in sizes.items()))


if __name__ == "__main__":
    main()

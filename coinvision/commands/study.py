"""``coinvision study ROOT``: the batch's predictions against the recorded outcomes.

Runs the batch on ROOT (reusing every toss folder of an earlier run that is complete and
valid, as ``coinvision batch --resume``), reads each toss's study fields from its toss.json,
and writes into the output folder ``study.json``, ``study.html`` and the study figures
(``docs/study-json.md``). Exit status: 0 every toss analysed; 1 some tosses failed or none
could be analysed (study.json is still written, with what could be computed); 2 usage or
input errors.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``coinvision study``."""
    parser.add_argument("root", metavar="ROOT", help="folder of tosses (as for batch)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output folder (default ./coinvision-out/<ROOT name>/; the "
                             "batch's, reused)")
    parser.add_argument("--no-plots", dest="plots", action="store_false",
                        help="no figures (study.html without them)")
    parser.add_argument("--toss-plots", action="store_true",
                        help="also the per-toss figures of the batch (slower)")
    parser.add_argument("--jobs", "-j", metavar="N", type=int, default=None,
                        help="parallel worker processes (default: all cores)")
    parser.add_argument("--pipeline", metavar="NAME|FILE", default="default",
                        help="pipeline name or .toml file (default: default)")
    parser.add_argument("--fps", metavar="F", type=float, default=None,
                        help="frames per second for every toss (overrides toss.json)")
    parser.add_argument("--json", action="store_true", help="print study.json to stdout")


def _print_summary(study: dict[str, Any], out: Path) -> None:
    pooled = study["pooled"]
    pp, ob = pooled["p_predicted"], pooled["same_side_observed"]
    n = study["tosses"]
    print(f"{n['total']} tosses, {len(study['throwers'])} thrower(s): {n['predicted']} "
          f"predicted, {n['with_outcome']} with an outcome")
    if pp:
        ci = pp["ci95"]
        ci_s = f" [{ci[0]:.4f}, {ci[1]:.4f}]" if ci else ""
        print(f"  predicted p = {pp['mean']:.4f}{ci_s} (95%, by thrower)")
    if ob:
        print(f"  observed same side = {ob['k']}/{ob['n']} = {ob['rate']:.4f} "
              f"[{ob['ci95'][0]:.4f}, {ob['ci95'][1]:.4f}]")
    t = study["test"]
    if t:
        print(f"  observed - predicted = {t['difference']:+.4f}, p-value {t['p_value']:.3g}"
              f" (binomial {t['p_value_binomial']:.3g})")
    print(f"results in {out}")


def run(args: argparse.Namespace) -> int:
    """Run the batch (reusing what is there), the study, and write its outputs."""
    from coinvision.batch.run import BatchConfig, default_out_dir, discover, run_batch
    from coinvision.errors import InputError
    from coinvision.ioutil import atomic_write_json, atomic_write_text
    from coinvision.study.analysis import analyse_study
    from coinvision.study.html import render_study_html
    from coinvision.study.load import study_records

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {args.jobs}")
    quiet = getattr(args, "quiet", False)
    root = Path(args.root)
    config = BatchConfig(jobs=args.jobs, pipeline=args.pipeline, resume=True,
                         plots=args.toss_plots, fps=args.fps,
                         worker_log_level=logging.DEBUG if getattr(args, "verbose", False)
                         else logging.ERROR)
    result = run_batch(root, out_dir=args.out or default_out_dir(root), config=config)
    sources, _ = discover(root)
    paths = {s.name: s.metadata_paths for s in sources}
    records = study_records(result.rows, paths)
    study = analyse_study(records)
    study["root"] = str(root)
    study["batch"] = {"tosses_csv": "tosses.csv", "ok": result.summary.get("ok"),
                      "error": result.summary.get("error"),
                      "reused": len(result.reused)}
    bad_fields = [f"{r['toss']}: {r['study_fields_error']}" for r in records
                  if r.get("study_fields_error")]
    study["notes"] += [f"study fields not read: {x}" for x in bad_fields]
    out = result.out_dir
    figures: list[tuple[str, str]] = []
    if args.plots:
        from coinvision.study.figures import write_figures

        figures = write_figures(study, out)
    study["figures"] = [name for name, _ in figures]
    atomic_write_json(out / "study.json", study)
    atomic_write_text(out / "study.html", render_study_html(study, figures, title=root.name))
    if not quiet:
        for note in study["notes"]:
            print(f"coinvision: study: {note}", file=sys.stderr)
    if args.json:
        import json

        print(json.dumps(study, indent=2, default=str))
    elif not quiet:
        _print_summary(study, out)
    if study["tosses"]["predicted"] == 0:
        print(f"coinvision: error: {root}: no toss could be analysed "
              f"({study['tosses']['total']} found); study.json has what could be computed",
              file=sys.stderr)
        return 1
    return result.exit_code

"""``coinvision TOSS`` / ``coinvision report TOSS``: analyse one toss and write its report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``coinvision report``."""
    parser.add_argument("toss", metavar="TOSS", help="a directory of frames or a video file")
    parser.add_argument("--out", metavar="DIR", type=Path,
                        help="output directory (default ./coinvision-out/<toss name>/)")
    parser.add_argument("--pipeline", metavar="NAME|FILE", default="default",
                        help="named pipeline (default, paper2007) or a pipeline .toml file")
    parser.add_argument("--fps", metavar="F", type=float,
                        help="frame rate, overriding toss.json and the video's metadata")
    parser.add_argument("--focal-px", metavar="F", type=float,
                        help="pinhole focal length in px, overriding toss.json (default: "
                             "estimated from the coin's two circles, or orthographic)")
    parser.add_argument("--no-plots", action="store_true",
                        help="skip the figures and report.html (faster)")
    parser.add_argument("--json", action="store_true",
                        help="print summary.json to stdout instead of the human summary")


def run(args: argparse.Namespace) -> int:
    """Analyse the toss, write the report, print the summary; 1 if it could not be analysed."""
    from coinvision.errors import InputError
    from coinvision.jit import collector_paused

    with collector_paused():  # the pipeline's modules: objects that live for the process
        from coinvision.report.run import write_toss_report
        from coinvision.report.summary import format_summary

    focal = getattr(args, "focal_px", None)
    if focal is not None and not (focal > 0 and focal < float("inf")):
        raise InputError(f"--focal-px must be a positive number of px, got {focal!r}")
    summary, out_dir = write_toss_report(args.toss, out_dir=args.out, pipeline=args.pipeline,
                                         fps=args.fps, plots=not args.no_plots,
                                         focal_px=focal)
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    elif not args.quiet:
        print(format_summary(summary))
        print(f"  report: {out_dir}")
    if summary.get("status") == "error":
        print(f"coinvision: error: {summary['toss']}: {summary['error']}", file=sys.stderr)
        return 1
    return 0

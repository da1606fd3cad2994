"""The command line: ``coinvision TOSS``, ``report``, ``batch``, ``render``, ``ptable``,
``info``, ``study``, ``calibrate``.

A thin layer: each subcommand lives in ``coinvision.commands.<name>`` with
``add_arguments(parser)`` and ``run(args) -> int``; heavy imports happen inside ``run``.
``coinvision TOSS`` is short for ``coinvision report TOSS``. Errors are one line on stderr;
exit statuses: 0 success, 1 could not be analysed, 2 usage or input error.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from coinvision import __version__
from coinvision.errors import CoinvisionError

COMMANDS: dict[str, str] = {
    "report": "analyse one toss (frames directory or video): psi, p, summary and plots",
    "batch": "analyse every toss under a directory into a per-toss p(psi) table",
    "render": "render synthetic footage of a tossed coin with known truth",
    "ptable": "p(psi) table, summary and stem-and-leaf plot from a list of psi values",
    "info": "what a toss or camera file holds (frames, size, bit depth, rates), not analysed",
    "study": "many throwers: predicted p from the footage against the recorded outcomes",
    "calibrate": "camera calibration (intrinsics, lens distortion) from chessboard images",
}


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are a single line on stderr, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _available(only: str | None = None) -> dict[str, object]:
    modules = {}
    for name in COMMANDS if only is None else (only,):
        try:
            modules[name] = importlib.import_module(f"coinvision.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"coinvision.commands.{name}":
                raise
    return modules


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The full argument parser, one subparser per available command (with ``only``, that
    command's alone: what parsing its arguments needs, without importing the others)."""
    parser = _Parser(
        prog="coinvision",
        description="Measure the precession angle psi of tossed coins from high-speed footage "
        "and the chance p(psi) that they land as they started. "
        "'coinvision TOSS' is short for 'coinvision report TOSS'.",
    )
    parser.add_argument("--version", action="version", version=f"coinvision {__version__}")
    common = _Parser(add_help=False)
    verbosity = common.add_mutually_exclusive_group()
    verbosity.add_argument("-q", "--quiet", action="store_true", help="only errors")
    verbosity.add_argument("-v", "--verbose", action="store_true", help="debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, module in _available(only).items():
        p = sub.add_parser(name, help=COMMANDS[name], description=COMMANDS[name],
                           parents=[common])
        module.add_arguments(p)  # type: ignore[attr-defined]
        p.set_defaults(_run=module.run)  # type: ignore[attr-defined]
    return parser


def _configure_logging(args: argparse.Namespace) -> None:
    level = logging.WARNING
    if getattr(args, "quiet", False):
        level = logging.ERROR
    elif getattr(args, "verbose", False):
        level = logging.DEBUG
    logging.basicConfig(level=level, format="coinvision: %(levelname)s: %(message)s",
                        stream=sys.stderr, force=True)
    logging.captureWarnings(True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line and return its exit status (never raises for user errors)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list and args_list[0] not in COMMANDS and not args_list[0].startswith("-"):
        args_list.insert(0, "report")
    # a command named first is parsed by its own subparser alone (its help, usage and
    # errors are the same; the others' modules are not imported)
    parser = build_parser(args_list[0] if args_list and args_list[0] in COMMANDS else None)
    try:
        args = parser.parse_args(args_list)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    _configure_logging(args)
    try:
        return int(args._run(args))
    except CoinvisionError as exc:
        print(f"coinvision: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("coinvision: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


def main_entry() -> NoReturn:
    """Console-script entry point: ``sys.exit(main())``.

    Before the process exits, everything still alive is moved out of the garbage
    collector's generations (``gc.freeze``): the interpreter's collection at exit would
    otherwise scan it all, numba's ≈ 10⁵ objects included (≈ 0.1–0.2 s of a single toss's
    run), to free memory that the process's end frees anyway.
    """
    status = main()
    gc.freeze()
    sys.exit(status)

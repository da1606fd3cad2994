"""Errors that the command line turns into one-line messages and exit statuses.

Exit statuses (the user contract): 0 success; 1 the input was read but could not be
analysed; 2 usage or input errors (bad option, missing path, unreadable input).
"""

from __future__ import annotations


class CoinvisionError(Exception):
    """Base class: a problem to report to the user in one line, with an exit status."""

    exit_code: int = 2


class InputError(CoinvisionError):
    """Bad usage or unreadable input (exit status 2). The message names the file."""

    exit_code = 2


class AnalysisError(CoinvisionError):
    """The input was read but could not be analysed (exit status 1)."""

    exit_code = 1

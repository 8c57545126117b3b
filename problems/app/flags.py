"""The command line's value checks: every number a flag takes is finite and within its range, said in one line.

:func:`number` makes an argparse ``type`` that refuses, with the flag's own words, what cannot apply:
``--nu 0`` (a friction must be > 0), ``--kappa-c inf``, ``--workers 0``; :class:`Parser` prints an
argparse error as one line (``gbr: error: argument --nu: ...; see gbr analyze --help``), exit 2.
"""

from __future__ import annotations

import argparse
import math
import re
import sys

__all__ = ["number", "Parser"]


def number(what: str, low: float | None = None, above: bool = False, high: float | None = None, integer: bool = False):
    """An argparse type: a finite float (an int with ``integer``) >= ``low`` (> ``low`` with ``above``) and <= ``high``.

    ``what`` names the value in the message (``a friction``, ``a number of workers``).
    """

    def parse(text: str):
        try:
            value = int(text, 10) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if integer else 'a number'} ({what})") from None
        if not integer and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text} is not a finite number ({what}); give a finite one")
        if low is not None and (value <= low if above else value < low):
            raise argparse.ArgumentTypeError(f"{text}: {what} must be {'>' if above else '>='} {low:g}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{text}: {what} must be <= {high:g}")
        return value

    parse.__name__ = "integer" if integer else "number"  # what argparse calls the type in its own messages
    return parse


# What a value starting with "-" must look like to be taken for a number, not a flag: argparse's own rule knows no
# exponent (--kappa-c -1e3 was "expected one argument").
_NEGATIVE = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block): ``gbr: error: <what>; see <prog> --help``, exit 2."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE

    def error(self, message):
        if message.endswith("expected one argument"):  # a value that looks like a flag (-x) or none at all
            message += " (a value that starts with '-' is written --flag=-value)"
        print(f"gbr: error: {message}; see {self.prog} --help", file=sys.stderr)
        sys.exit(2)

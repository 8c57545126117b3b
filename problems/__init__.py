"""Named problems and problem files of gbr: the paper's experiments and the TOML format that describes them.

The format lives in :mod:`problems.schema` (tables and keys), :mod:`problems.checks` (the checkers
of single values), :mod:`problems.defaults` (read from the ocp and models dataclasses),
:mod:`problems.spec` (:class:`ProblemSpec` and its builders) and :mod:`problems.tomlfile` (reading
and writing); sweep files in :mod:`problems.sweepfile`; the named problems in :mod:`problems.catalog`.
Importing it loads no solver, nor does checking a file (for now, single shooting's aside).  The application (the ``gbr`` command, its
outputs, plots, comparisons and benchmarks) is :mod:`problems.app`.
"""

from .catalog import PAPER_NUMBERS, UnknownProblemError, entries, get, names, scenario
from .schema import ProblemFileError
from .spec import ProblemSpec
from .tomlfile import dumps, from_dict, load, parse

__all__ = [
    "ProblemFileError", "ProblemSpec", "parse", "load", "dumps", "from_dict",
    "get", "names", "entries", "scenario", "UnknownProblemError", "PAPER_NUMBERS",
]

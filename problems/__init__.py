"""Named problems and problem files of gbr: the paper's experiments and the TOML format that describes them.

The format lives in :mod:`problems.schema` (keys, defaults, checks), :mod:`problems.spec`
(:class:`ProblemSpec` and its builders) and :mod:`problems.tomlfile` (reading and writing);
the named problems in :mod:`problems.catalog`.  The application (the ``gbr`` command, its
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

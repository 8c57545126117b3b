"""Named problems and problem files of gbr: the paper's experiments and the TOML format that describes them."""

from .catalog import PAPER_NUMBERS, UnknownProblemError, entries, get, names, scenario
from .spec import ProblemFileError, ProblemSpec, dumps, from_dict, load, parse

__all__ = [
    "ProblemFileError", "ProblemSpec", "parse", "load", "dumps", "from_dict",
    "get", "names", "entries", "scenario", "UnknownProblemError", "PAPER_NUMBERS",
]

"""Named problems and problem files of gbr: the paper's experiments and the TOML format that describes them.

The format lives in :mod:`problems.schema` (tables and keys), :mod:`problems.checks` (the checkers
of single values), :mod:`problems.defaults` (read from the ocp and models dataclasses),
:mod:`problems.spec` (:class:`ProblemSpec` and its builders) and :mod:`problems.tomlfile` (reading
and writing); sweep files in :mod:`problems.sweepfile`; the named problems in :mod:`problems.catalog`.
Importing it loads nothing until a name is used, and no solver then, nor does checking a file (for now, single shooting's aside).  The application (the ``gbr`` command, its
outputs, plots, comparisons and benchmarks) is :mod:`problems.app`.
"""

from models.lazy import lazy_exports

# Loaded on first use: `gbr` installs its signal handlers before the catalogue (and numpy) are imported.
_EXPORTS = {"ProblemFileError": "checks", "ProblemSpec": "spec",
            **dict.fromkeys(("parse", "load", "dumps", "from_dict"), "tomlfile"),
            **dict.fromkeys(("get", "names", "entries", "scenario", "UnknownProblemError", "PAPER_NUMBERS"), "catalog")}
__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

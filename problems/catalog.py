"""The named problems: the paper's experiments (:mod:`problems.paper`) and gbr's own scenarios in a world
(:mod:`problems.world_scenarios`), each reachable by a descriptive name (``min-time``), by the number of its figure in
the paper (``fig7``), and by the paper's own label (``simus4``), as a :class:`problems.spec.ProblemSpec` (validated
exactly as a problem file is).  A bare ``figN`` of a two-variant figure (``fig1``, ``fig8``, ``fig9``, ``fig10``,
``fig16``) names a scenario: :func:`scenario` lists its variants, :func:`get` refuses it with a message that names them.
The closed-loop comparisons (``gbr compare NAME``) and the notes of results/README.md are here too.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Callable

from . import paper, world_scenarios as world
from .paper import CAPTION_SPLITS, PAPER_NUMBERS, PAPER_RADIUS_FIRST_PASS, caption_split
from .schema import ProblemFileError
from .spec import ProblemSpec
from .tomlfile import from_dict

__all__ = ["get", "names", "entries", "scenario", "scenarios", "aliases", "notes", "comparisons", "UnknownProblemError", "PAPER_NUMBERS",
           "CAPTION_SPLITS", "caption_split", "PAPER_RADIUS_FIRST_PASS", "COMPARISONS", "Comparison", "MISMATCH"]


class UnknownProblemError(ProblemFileError):
    """No named problem has this name; the message lists close matches or the variants of a bare ``figN``."""


# An optimum and the feedback law it is compared with (gbr compare NAME: time to target and the largest herd radius of each).
COUNTERPARTS = {"fig17-optimal": "fig17", "fig19-optimal": "fig19"}
# Where gbr reproduce writes each of those comparisons: fig19-optimal-vs-fig19.
HELD = {f"{ref}-vs-{law}": ref for ref, law in COUNTERPARTS.items()}


@dataclass(frozen=True)
class _Entry:
    alias: str
    label: str  # the paper's own label (simus4, feedback0, ...); a variant of ours adds a suffix (simus2-escobedo, simus8-summed)
    title: str  # what `gbr list` shows: a few words
    factory: Callable[[], dict]

    def document(self) -> dict:
        return self.factory()


_ENTRIES = [
    _Entry("fig1a", "multi-left", "circumvention with kappa_c = 1: the herd rotates", paper.fig1a),
    _Entry("fig1b", "multi-right", "circumvention, then pursuit from t = 10: linear motion", paper.fig1b),
    _Entry("fig3", "simus1", "off-bang-off control fitted to reach (-1, 1)", paper.fig3),
    _Entry("fig4", "multi_target", "one evader led through six waypoints by off-bang-off controls", paper.fig4),
    _Entry("fig4-multiphase", "multi_target-multiphase", "as fig4, the multi-phase optimum", paper.fig4_multiphase),
    _Entry("fig5", "simus2", "constant control fitted to reach (-1, 1)", paper.fig5),
    _Entry("fig5-escobedo", "simus2-escobedo", "the caption's constant control, escobedo-2016 kernels", paper.fig5_escobedo),
    _Entry("fig5-caption", "simus2-caption", "the caption's constant control with the paper's kernels (evidence)", paper.fig5_caption),
    _Entry("fig6", "simus3", "minimum running cost, one driver", paper.fig6),
    _Entry("fig6-tf", "simus3-fixed", "as fig6, t_f fixed at the paper's 8.447", lambda: paper.fixed_time(paper.fig6, "fig6-tf", 8.447)),
    _Entry("fig7", "simus4", "minimum time, one driver", paper.fig7),
    _Entry("fig8a", "simus5-running", "minimum running cost, two drivers", lambda: paper.two_drivers("a")),
    _Entry("fig8a-tf", "simus5-running-fixed", "as fig8a, t_f fixed at the paper's 10.1166",
           lambda: paper.fixed_time(lambda: paper.two_drivers("a"), "fig8a-tf", 10.1166)),
    _Entry("fig8b", "simus5-time", "minimum time, two drivers", lambda: paper.two_drivers("b")),
    _Entry("fig8b-tf", "simus5-time-fixed", "as fig8b, t_f fixed at the paper's 6.9578 (K = 300)",
           lambda: paper.fixed_time(lambda: paper.two_drivers("b"), "fig8b-tf", 6.9578, intervals=300)),
    _Entry("fig8b-tf-k100", "simus5-time-fixed-k100", "as fig8b-tf on K = 100 (the grid check)",
           lambda: paper.fixed_time(lambda: paper.two_drivers("b"), "fig8b-tf-k100", 6.9578, suffix="-fixed-time-k100")),
    _Entry("fig9a", "simus6-running", "minimum running cost, two drivers from opposite sides", lambda: paper.opposite_drivers("a")),
    _Entry("fig9b", "simus6-time", "minimum time, two drivers from opposite sides", lambda: paper.opposite_drivers("b")),
    _Entry("fig10a", "simus7-running", "minimum running cost, two drivers and two evaders", lambda: paper.two_by_two("a")),
    _Entry("fig10b", "simus7-time", "minimum time, two drivers and two evaders", lambda: paper.two_by_two("b")),
    _Entry("fig11", "simus8-0", "stabilisation at (1, 1), one driver", paper.fig11),
    _Entry("fig11-k400", "simus8-0-k400", "as fig11 on K = 400 (the grid check)", lambda: paper.grid(paper.fig11, "fig11-k400", 400)),
    _Entry("fig12", "simus8-1", "stabilisation at (1, 1), two drivers", paper.fig12),
    _Entry("fig12-fine", "simus8-1-fine", "as fig12 on a 2000 times finer local error (evidence)", paper.fig12_fine),
    _Entry("fig13", "simus8", "stabilisation at (1, 1), four drivers", paper.fig13),
    _Entry("fig13-sum", "simus8-summed", "as fig13, the drivers' cost terms summed (the paper's numbers)", paper.fig13_sum),
    _Entry("fig13-sum-k100", "simus8-summed-k100", "as fig13-sum on K = 100 (the grid check)", lambda: paper.grid(paper.fig13_sum, "fig13-sum-k100", 100)),
    _Entry("fig13-sum-k400", "simus8-summed-k400", "as fig13-sum on K = 400 (the grid check)", lambda: paper.grid(paper.fig13_sum, "fig13-sum-k400", 400)),
    _Entry("fig14", "simus9", "stabilisation of a 16-evader herd by four drivers", paper.fig14),
    _Entry("fig15", "simus10", "as fig14 without flocking", paper.fig15),
    _Entry("fig16a", "feedback0-one", "the feedback law, one driver", lambda: paper.fig16("a")),
    _Entry("fig16b", "feedback0-two", "the feedback law, two drivers", lambda: paper.fig16("b")),
    _Entry("fig17", "feedback1", "the feedback law herding 16 evaders", paper.fig17),
    _Entry("fig18", "feedback3", "as fig17 with the release hysteresis", paper.fig18),
    _Entry("fig17-off-line", "feedback1-off-line", "as fig17, the driver off the line behind the herd", lambda: paper.off_line(paper.fig17, "fig17-off-line")),
    _Entry("fig18-off-line", "feedback3-off-line", "as fig18, the driver off the line behind the herd", lambda: paper.off_line(paper.fig18, "fig18-off-line")),
    _Entry("fig19", "feedback4", "as fig18 with three drivers", paper.fig19),
    _Entry("fig17-optimal", "feedback1-optimal", "fig17's set-up solved: one driver, the herd to (4, 4) in minimum time", paper.fig17_optimal),
    _Entry("fig19-optimal", "feedback4-optimal", "fig19's set-up solved: three drivers, the herd to (4, 4) in minimum time", paper.fig19_optimal),
    _Entry("obstacle", "world-pond", "Figure 7 with a pond across its path", world.obstacle),
    _Entry("obstacle-both", "world-pond-both", "as obstacle, the driver keeping out too", lambda: world.obstacle("both")),
    _Entry("gate", "world-gate", "a herd of 8 through a gate into a pen", world.gate),
    _Entry("gate-16", "world-gate-16", "a herd of 16 through a gate into a pen", lambda: world.gate(16, world.FOUR_GATE_DRIVERS, post=0.235)),
    _Entry("corridor", "world-corridor", "a driver leads a herd of 8 along a corridor with a bend", world.corridor),
]

# Bare figN of a two-variant figure: (variant a, its meaning), (variant b, its meaning); and the paper's label.
_SCENARIOS = {
    "fig1": (("fig1a", "left: kappa_c = 1 throughout"), ("fig1b", "right: kappa_c switched off at t = 10"), "multi"),
    "fig8": (("fig8a", paper.RUNNING), ("fig8b", paper.TIME), "simus5"),
    "fig9": (("fig9a", paper.RUNNING), ("fig9b", paper.TIME), "simus6"),
    "fig10": (("fig10a", paper.RUNNING), ("fig10b", paper.TIME), "simus7"),
    "fig16": (("fig16a", "one driver"), ("fig16b", "two drivers"), "feedback0"),
}
_NOT_PROBLEMS = {"fig2": "fig2 is the plot of the kernels f_d, f_e, psi_d, psi_e, not a problem"}


# A 1 % friction mismatch: the evaders' friction in the plant of a closed-loop comparison is 1.01 times the model's.
MISMATCH = 1.01


@dataclass(frozen=True)
class Comparison:
    """A named closed-loop comparison (``gbr compare NAME``, run by :mod:`problems.app.mpc`): not a problem, but MPC on
    ``base``'s set-up against ``against`` (its open-loop optimum, or its feedback law), both on a plant whose evaders
    have :data:`MISMATCH` times the model's friction."""

    base: str
    against: str  # "open loop" or "feedback"
    mpc: dict  # the loop's [mpc] table
    method: dict  # [method] overrides of the plans

    @property
    def title(self) -> str:
        return f"{self.base}'s {'open-loop optimum' if self.against == 'open loop' else 'feedback law'} against MPC on a mismatched plant"

    @property
    def description(self) -> str:
        return f"{self.base}'s set-up, {self.against} against MPC, the evaders' friction {MISMATCH:g} x the model's in the plant"


# fig12: the open-loop optimum against MPC; fig16a and fig18: their feedback laws against MPC on the same set-up (a guidance
# problem with the law's target).
COMPARISONS = {
    "fig12-mpc": Comparison("fig12", "open loop", {"step": 0.3}, {}),
    "fig16a-mpc": Comparison("fig16a", "feedback", {"step": 0.1}, {"intervals": 40}),
    # the herd in the reduced space: one step's NLP is the 2 K controls and t_f, whatever the herd
    "fig18-mpc": Comparison("fig18", "feedback", {"step": 1.0}, {"transcription": "single-shooting", "intervals": 40}),
    # a world on the mismatched plant: every evader through the gate, none through the fence (the largest constraint value)
    "gate-mpc": Comparison("gate", "open loop", {"step": 0.5}, {"intervals": 20}),
}

_BY_ALIAS = {e.alias: e for e in _ENTRIES}
_NAMES: dict[str, str] = {}  # descriptive name -> alias, filled lazily (the names live in the documents)


def _names() -> dict[str, str]:
    if not _NAMES:
        for e in _ENTRIES:
            _NAMES[e.document()["name"]] = e.alias
    return _NAMES


def _normalise(name) -> str:
    return str(name).strip().lower().replace("_", "-")


def _resolve(name) -> str:
    """Alias of a named problem, or raise UnknownProblemError (scenarios included)."""
    key = _normalise(name)
    if key in _BY_ALIAS:
        return key
    if key in _names():
        return _names()[key]
    labels = {_normalise(e.label): e.alias for e in _ENTRIES}
    if key in labels:
        return labels[key]
    scen = {s[2]: fig for fig, s in _SCENARIOS.items()}
    if key in scen:
        key = scen[key]
    if key in _SCENARIOS:
        (a, what_a), (b, what_b), _ = _SCENARIOS[key]
        raise UnknownProblemError(f"{key} has two variants: {a} ({what_a}) and {b} ({what_b}); `gbr compare {key}` runs both", key)
    if key in _NOT_PROBLEMS:
        raise UnknownProblemError(_NOT_PROBLEMS[key], key)
    if key in COMPARISONS:
        c = COMPARISONS[key]
        raise UnknownProblemError(f"{key} is a closed-loop comparison ({c.title}), not a problem: `gbr compare {key}` runs it; "
                                  f"`gbr show {c.base}` shows its problem", key)
    choices = list(_BY_ALIAS) + list(_names()) + list(labels) + list(_SCENARIOS) + list(COMPARISONS)
    close = difflib.get_close_matches(key, choices, n=4, cutoff=0.5)
    hint = f"did you mean {', '.join(close)}?" if close else "`gbr list` shows them all"
    raise UnknownProblemError(f"no named problem {name!r}; {hint}", str(name))


def get(name: str, method: dict | None = None) -> ProblemSpec:
    """The named problem ``name`` (descriptive name, figure alias or paper label) as a validated spec.

    Parameters
    ----------
    name : str
        ``"min-time"``, ``"fig7"`` or ``"simus4"`` (case-insensitive).
    method : dict, optional
        Overrides of the ``[method]`` table (``{"transcription": "multiple-shooting", "intervals": 50}``),
        validated like the file's.
    """
    alias = _resolve(name)
    doc = _BY_ALIAS[alias].document()
    if method:
        if not isinstance(method, dict):
            raise ProblemFileError(f"method overrides must be a dict of [method] keys, got {type(method).__name__}", "method")
        doc["method"] = dict(doc.get("method", {})) | dict(method)
    return from_dict(doc, source=f"<named problem {alias}>")


def names() -> list[str]:
    """Descriptive names of every named problem, in the paper's order."""
    return [e.document()["name"] for e in _ENTRIES]


def aliases() -> list[str]:
    """Figure aliases of every named problem, in the paper's order (``fig1a`` ... ``fig19``)."""
    return [e.alias for e in _ENTRIES]


def entries() -> list[dict]:
    """One dict per named problem: ``name``, ``alias``, ``label`` (the paper's), ``title`` (a few words), ``size`` ("MxN"),
    ``kind``, ``description``."""
    out = []
    for e in _ENTRIES:
        spec = from_dict(e.document(), source=f"<named problem {e.alias}>")
        out.append({"name": spec.name, "alias": e.alias, "label": e.label, "title": e.title, "size": spec.size, "kind": spec.kind,
                    "description": spec.description})
    return out


def comparisons() -> list[dict]:
    """One dict per named closed-loop comparison, as :func:`entries` has them (``kind`` "comparison", the base problem's
    ``size``), plus ``base``."""
    out = []
    for alias, c in COMPARISONS.items():
        size = from_dict(_BY_ALIAS[c.base].document(), source=f"<named problem {c.base}>").size
        out.append({"alias": alias, "base": c.base, "size": size, "kind": "comparison", "title": c.title, "description": c.description})
    return out


def scenarios() -> dict[str, tuple[str, str]]:
    """The bare two-variant aliases (``fig8`` -> ``("fig8a", "fig8b")``), which `gbr compare` runs side by side."""
    return {fig: (s[0][0], s[1][0]) for fig, s in _SCENARIOS.items()}


def scenario(name: str) -> list[str]:
    """Figure aliases of a scenario: both variants of a bare two-variant ``figN`` (``fig8`` -> ``[fig8a, fig8b]``),
    or the one alias of a single named problem."""
    key = _normalise(name)
    scen = {s[2]: fig for fig, s in _SCENARIOS.items()}
    key = scen.get(key, key)
    if key in _SCENARIOS:
        return [_SCENARIOS[key][0][0], _SCENARIOS[key][1][0]]
    return [_resolve(name)]


# Why an experiment's numbers differ from the paper (results/README.md's notes): one Markdown paragraph per
# experiment in problems/notes/<alias>.md, wrapped as prose is; its {experiment.key.path:format} placeholders
# are filled in from the summaries by gbr reproduce (problems.app.results_notes).
NOTES_FOLDER = "notes"


def notes() -> dict[str, str]:
    """``{alias: note}`` for every experiment that has a note, in the paper's order; each note is its file's lines
    joined by single spaces (one paragraph), read from the installed package's data."""
    from importlib import resources

    folder = resources.files(__package__).joinpath(NOTES_FOLDER)
    out = {}
    for alias in aliases():
        path = folder.joinpath(f"{alias}.md")
        if path.is_file():
            out[alias] = " ".join(line.strip() for line in path.read_text(encoding="utf-8").splitlines() if line.strip())
    return out

"""A user's own terms on any problem: path and terminal constraints, running and terminal costs.

Each term is a function of a :class:`ocp.view.View` -- the agents' positions and velocities, the
barycenter, distances, the controls at one time, by name -- returning a CasADi expression (a scalar,
or a vector of several rows), and has a name::

    from ocp.terms import PathConstraint, RunningCost
    pond = PathConstraint("pond", lambda v: 0.3 - v.distance(v.evader_position(0), ca.DM([-0.25, 0.75])))
    problem = problem.with_terms(pond, RunningCost("speed", lambda v: ca.sumsqr(v.driver_velocity(0)), weight=1e-3))

* :class:`PathConstraint` ``g(view) <= 0`` at every time of the horizon (or from ``start`` on, fixed horizons).
  Every transcription imposes it at its constraint points: collocation at every collocation point
  (and the interval end where it is not one, Gauss--Legendre), multiple shooting at the end of every
  RK4 substep.  Between those points the trajectory can bend into the forbidden side; the *back-off*
  (``margin``) keeps it out: ``g(view) + margin <= 0`` at the points.  ``margin = None`` (the default)
  chooses it from the spacing ``delta`` of the constraint points and the warm start's largest speed
  ``v`` and acceleration ``a`` of any agent: a path deviates from the chord between two points by at
  most ``a delta^2 / 8``, and a chord of length ``v delta`` dips ``(v delta)^2 / (8 rho)`` into a
  boundary of curvature radius ``rho`` (``curvature_radius``, default 1), so
  ``margin = 1.5 (a + v^2 / rho) delta^2 / 8`` for a ``g`` that is a distance (gradient of norm 1 in
  the positions).  ``weight`` makes it soft instead: the penalty ``weight int max(0, g)^2 dt``, a term
  of J of its own name.
* :class:`TerminalConstraint` ``g(view at t_f) <= 0`` (soft with ``weight``: ``weight max(0, g)^2``).
* :class:`RunningCost` ``weight int f(view) dt`` and :class:`TerminalCost` ``weight f(view at t_f)``.

``problem.with_terms(*terms)`` returns a new problem with them (problems are frozen); their costs join
the pricing of the trajectory (:mod:`ocp.costs`), their constraints the NLP, and the verification checks
every hard constraint densely on the re-simulation (a violation beyond the verify tolerance: not verified).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from .errors import ParameterError

__all__ = ["PathConstraint", "TerminalConstraint", "RunningCost", "TerminalCost", "Term", "check_terms", "auto_margin", "MARGIN_SAFETY"]

# The automatic back-off is this multiple of the bound on the dip between two constraint points.
MARGIN_SAFETY = 1.5


def _check(kind: str, name, fun, weight, allow_none_weight: bool):
    if not isinstance(name, str) or not name.strip() or not name.replace("_", "").replace("-", "").isalnum():
        raise ParameterError(kind, "name", f"name = {name!r}: give a term a name of letters, digits, - and _ (it names a cost term or a constraint)")
    if not callable(fun):
        raise ParameterError(kind, "g" if "Constraint" in kind else "f", f"{kind} {name!r}: give a function of an ocp.view.View")
    if weight is None and allow_none_weight:
        return
    if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not math.isfinite(weight) or weight <= 0:
        raise ParameterError(kind, "weight", f"{kind} {name!r}: weight = {weight!r} must be a finite number > 0")


@dataclass(frozen=True)
class PathConstraint:
    """``g(view) <= 0`` at every time (module docstring); soft (a penalty of J) when ``weight`` is given.

    ``start``: the time from which it holds (a fixed horizon only; 0: from the start).  ``margin``: the back-off
    (None: automatic).  ``curvature_radius``: the smallest radius of curvature of the boundary ``g = 0`` in the
    positions (for the automatic back-off; a straight boundary is infinite).
    """

    name: str
    g: Callable
    weight: float | None = None
    margin: float | None = None
    start: float = 0.0
    curvature_radius: float = 1.0
    source: object = field(default=None, compare=False, repr=False)  # what made it (an ocp.world obstacle): a continuation rescales it

    kind = "path"

    def __post_init__(self):
        _check("PathConstraint", self.name, self.g, self.weight, True)
        if self.margin is not None and not (isinstance(self.margin, (int, float)) and math.isfinite(self.margin) and self.margin >= 0):
            raise ParameterError("PathConstraint", "margin", f"PathConstraint {self.name!r}: margin = {self.margin!r} must be a number >= 0, or None (automatic)")
        if not (isinstance(self.start, (int, float)) and math.isfinite(self.start) and self.start >= 0):
            raise ParameterError("PathConstraint", "start", f"PathConstraint {self.name!r}: start = {self.start!r} must be a time >= 0")
        if not (isinstance(self.curvature_radius, (int, float)) and self.curvature_radius > 0):
            raise ParameterError("PathConstraint", "curvature_radius", f"PathConstraint {self.name!r}: curvature_radius = {self.curvature_radius!r} must be > 0")

    @property
    def hard(self) -> bool:
        return self.weight is None


@dataclass(frozen=True)
class TerminalConstraint:
    """``g(view at t_f) <= 0``; soft (``weight max(0, g)^2``, a term of J) when ``weight`` is given."""

    name: str
    g: Callable
    weight: float | None = None
    source: object = field(default=None, compare=False, repr=False)

    kind = "terminal"

    def __post_init__(self):
        _check("TerminalConstraint", self.name, self.g, self.weight, True)

    @property
    def hard(self) -> bool:
        return self.weight is None


@dataclass(frozen=True)
class RunningCost:
    """``weight int f(view) dt``, a term of J named ``name``."""

    name: str
    f: Callable
    weight: float = 1.0

    kind = "running"

    def __post_init__(self):
        _check("RunningCost", self.name, self.f, self.weight, False)


@dataclass(frozen=True)
class TerminalCost:
    """``weight f(view at t_f)``, a term of J named ``name``."""

    name: str
    f: Callable
    weight: float = 1.0

    kind = "terminal-cost"

    def __post_init__(self):
        _check("TerminalCost", self.name, self.f, self.weight, False)


Term = PathConstraint | TerminalConstraint | RunningCost | TerminalCost


def check_terms(problem, terms) -> tuple:
    """The terms of ``problem`` checked: each a term object, names unique and none a name of J's own terms."""
    from .costs import TERM_NAMES

    out = tuple(terms)
    own = set(TERM_NAMES[problem.kind]) | {"total"}
    seen = set()
    for term in out:
        if not isinstance(term, (PathConstraint, TerminalConstraint, RunningCost, TerminalCost)):
            raise ParameterError(type(problem).__name__, "terms", f"terms: {term!r} is not an ocp.terms term (PathConstraint, TerminalConstraint, "
                                                                  "RunningCost, TerminalCost)")
        if term.name in own or term.name in seen:
            raise ParameterError(type(problem).__name__, "terms", f"terms: the name {term.name!r} is taken (J's own terms are {', '.join(sorted(own))}, "
                                                                  "and each term has its own name); rename it")
        seen.add(term.name)
        if isinstance(term, PathConstraint) and term.start > 0 and problem.kind == "guidance" and problem.horizon.free:
            raise ParameterError(type(problem).__name__, "terms", f"terms: path constraint {term.name!r} starts at t = {term.start:g}, but the final "
                                                                  "time is free (the grid moves with it); give start = 0 or a fixed horizon")
    return out


def auto_margin(term: PathConstraint, spacing: float, speed: float, acceleration: float) -> float:
    """The back-off of a hard path constraint (module docstring): its own ``margin``, or ``1.5 (a + v^2 / rho) delta^2 / 8``."""
    if term.margin is not None:
        return float(term.margin)
    return MARGIN_SAFETY * (acceleration + speed**2 / term.curvature_radius) * spacing**2 / 8.0

"""Optimal control problems of the herding model: what is minimised, over which horizon, within which bounds.

Guidance (the paper's OCP0)::

    J = (1/N) sum_i |u_ei(t_f) - u_f|^2 + (delta_running / M) sum_j int kappa_c_j^2 dt + delta_time t_f

Stabilisation (Section 4.4), over a fixed horizon::

    J = (1/N) sum_i int |u_ei - u_f|^2 dt + delta_state int (1/N) sum_i |u_ei'|^2 dt
        + delta_state int (1/M) sum_j (|u_dj - u_f|^2 + |u_dj'|^2) dt
        + (delta_running / M) sum_j int kappa_c_j^2 dt

``driver_terms = "sum"`` drops the ``1/M`` of the driver sums (the kappa_c term of both
kinds, the drivers' state term of stabilisation): each driver's terms then weigh as in a
one-driver problem.  The default ``"mean"`` is the cost as the paper prints it; the paper's
Figure 13 numbers are those of the summed cost (results/README.md).

Waypoints (the paper's Figure 4), P phases of free durations T_1, ..., T_P, the evaders at
waypoint w_p at the end of phase p::

    J = weight sum_p (1/N) sum_i |u_ei(T_1 + ... + T_p) - w_p|^2
        + (delta_running / M) sum_j int kappa_c_j^2 dt + delta_time (T_1 + ... + T_P)
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from models.herding import HerdingModel

from .errors import ParameterError

__all__ = ["Horizon", "ControlBounds", "GuidanceProblem", "StabilizationProblem", "WaypointsProblem", "DEFAULT_REACH_TOLERANCE", "DRIVER_TERMS"]

DEFAULT_REACH_TOLERANCE = 0.05
DRIVER_TERMS = ("mean", "sum")


def _pair(owner, name, value) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ParameterError(owner, name, f"{name} must be a pair [lower, upper] of numbers (got {value!r})") from None
    if arr.shape != (2,):
        raise ParameterError(owner, name, f"{name} must be a pair [lower, upper] (got {np.asarray(value).tolist()})")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(owner, name, f"{name} must be finite numbers (got {arr.tolist()})")
    if arr[0] > arr[1]:
        raise ParameterError(owner, name, f"{name} = {arr.tolist()} is inverted: give [lower, upper] with lower <= upper")
    return float(arr[0]), float(arr[1])


@dataclass(frozen=True)
class Horizon:
    """A fixed final time (``final_time`` a number) or a free one within ``bounds``."""

    final_time: float | None = None
    bounds: tuple[float, float] = (0.5, 30.0)

    def __post_init__(self):
        lo, hi = _pair("Horizon", "bounds", self.bounds)
        if lo <= 0:
            raise ParameterError("Horizon", "bounds", f"bounds = [{lo}, {hi}]: the lower bound on t_f must be > 0")
        object.__setattr__(self, "bounds", (lo, hi))
        if self.final_time is not None:
            t = float(self.final_time)
            if not np.isfinite(t) or t <= 0:
                raise ParameterError("Horizon", "final_time", f"final_time = {self.final_time} must be a finite number > 0, or None (free)")
            object.__setattr__(self, "final_time", t)

    @property
    def free(self) -> bool:
        return self.final_time is None


@dataclass(frozen=True)
class ControlBounds:
    """Bounds per control, the same for every driver; equal bounds fix a control (``pursuit=(1, 1)`` is kappa_p = 1)."""

    pursuit: tuple[float, float] = (0.0, 1.0)
    circumvention: tuple[float, float] = (-5.0, 5.0)

    def __post_init__(self):
        object.__setattr__(self, "pursuit", _pair("ControlBounds", "pursuit", self.pursuit))
        object.__setattr__(self, "circumvention", _pair("ControlBounds", "circumvention", self.circumvention))


class _ProblemBase:
    """What every problem has beside its own fields: the weights of the driver sums (``driver_terms`` "mean" or
    "sum"), and the user's terms (:mod:`ocp.terms`)."""

    def with_terms(self, *terms):
        """A new problem with ``terms`` (:mod:`ocp.terms`: path and terminal constraints, running and terminal costs) added."""
        return replace(self, terms=tuple(self.terms) + tuple(terms))

    @property
    def hard_constraints(self) -> tuple:
        """The hard path and terminal constraints among the terms."""
        return tuple(t for t in self.terms if t.kind in ("path", "terminal") and t.hard)

    @property
    def driver_factor(self) -> float:
        """What multiplies a driver average (1/M) sum_j: 1 for "mean", M for "sum"."""
        return float(self.model.n_drivers) if self.driver_terms == "sum" else 1.0

    @property
    def running_weight(self) -> float:
        """The weight of the unweighted running cost (1/M) sum_j int kappa_c_j^2 dt in J."""
        return self.delta_running * self.driver_factor


def _check_common(problem):
    _check_model_and_state(problem)
    target = np.asarray(problem.target, dtype=float).ravel()
    if target.shape != (2,) or not np.all(np.isfinite(target)):
        raise ParameterError(type(problem).__name__, "target", f"target must be two finite numbers [x, y] (got {np.asarray(problem.target).tolist()})")
    object.__setattr__(problem, "target", target)
    _check_weights_and_tolerance(problem)


def _check_model_and_state(problem):
    if not isinstance(problem.model, HerdingModel):
        raise TypeError("model must be a models.HerdingModel")
    x0 = np.asarray(problem.x0, dtype=float).ravel()
    if x0.shape != (problem.model.n_states,):
        raise ParameterError(type(problem).__name__, "x0", f"x0 must have {problem.model.n_states} entries (4 per agent), got {x0.size}")
    object.__setattr__(problem, "x0", x0)


def _check_weights_and_tolerance(problem):
    for name in ("delta_running", "delta_time", "delta_state"):
        if hasattr(problem, name):
            v = float(getattr(problem, name))
            if not np.isfinite(v) or v < 0:
                raise ParameterError(type(problem).__name__, name, f"{name} = {v} must be a finite number >= 0")
            object.__setattr__(problem, name, v)
    if problem.driver_terms not in DRIVER_TERMS:
        raise ParameterError(type(problem).__name__, "driver_terms", f"driver_terms = \"{problem.driver_terms}\": give \"mean\" ((1/M) sum_j, the paper's printed cost) or \"sum\" (sum_j)")
    tol = float(problem.reach_tolerance)
    if not np.isfinite(tol) or tol <= 0:
        raise ParameterError(type(problem).__name__, "reach_tolerance", f"reach_tolerance = {tol} must be > 0")
    if problem.terms:
        from .terms import check_terms

        object.__setattr__(problem, "terms", check_terms(problem, problem.terms))
    else:
        object.__setattr__(problem, "terms", ())


@dataclass(frozen=True)
class GuidanceProblem(_ProblemBase):
    """Bring the evaders to ``target`` at the final time (cost OCP0 of the paper)."""

    model: HerdingModel
    x0: np.ndarray
    target: np.ndarray
    delta_running: float = 0.001
    delta_time: float = 0.01
    horizon: Horizon = field(default_factory=Horizon)
    controls: ControlBounds = field(default_factory=ControlBounds)
    reach_tolerance: float = DEFAULT_REACH_TOLERANCE
    name: str = "guidance"
    driver_terms: str = "mean"
    terms: tuple = ()

    kind = "guidance"

    def __post_init__(self):
        _check_common(self)


@dataclass(frozen=True)
class StabilizationProblem(_ProblemBase):
    """Hold the herd and the drivers near ``target`` over a fixed horizon (Section 4.4)."""

    model: HerdingModel
    x0: np.ndarray
    target: np.ndarray
    final_time: float = 40.0
    delta_running: float = 0.1
    delta_state: float = 0.1
    controls: ControlBounds = field(default_factory=ControlBounds)
    reach_tolerance: float = DEFAULT_REACH_TOLERANCE
    name: str = "stabilization"
    driver_terms: str = "mean"
    terms: tuple = ()

    kind = "stabilization"

    def __post_init__(self):
        _check_common(self)
        t = float(self.final_time)
        if not np.isfinite(t) or t <= 0:
            raise ParameterError("StabilizationProblem", "final_time", f"final_time = {self.final_time} must be a finite number > 0 (stabilisation has a fixed horizon)")
        object.__setattr__(self, "final_time", t)

    @property
    def horizon(self) -> Horizon:
        return Horizon(final_time=self.final_time, bounds=(self.final_time, self.final_time))


@dataclass(frozen=True)
class WaypointsProblem(_ProblemBase):
    """Lead the evaders through ``waypoints`` in order: one phase per waypoint, each of free duration (Figure 4).

    Phase p ends when the evaders should be at ``waypoints[p]``; its duration T_p lies within
    ``duration_bounds``.  The cost (module docstring) weighs the squared misses by ``waypoint_weight``,
    the running cost by ``delta_running`` and the total time T_1 + ... + T_P by ``delta_time``.
    A solution "reached" the waypoints when the barycenter of the evaders passes within
    ``reach_tolerance`` of each one at its arrival time.  Figure 4 holds kappa_p = 1
    (``controls.pursuit = (1, 1)``), as the paper's off-bang-off construction does.
    """

    model: HerdingModel
    x0: np.ndarray
    waypoints: np.ndarray
    delta_running: float = 0.001
    delta_time: float = 0.01
    duration_bounds: tuple[float, float] = (0.05, 30.0)
    controls: ControlBounds = field(default_factory=ControlBounds)
    reach_tolerance: float = DEFAULT_REACH_TOLERANCE
    name: str = "waypoints"
    driver_terms: str = "mean"
    waypoint_weight: float = 1.0
    terms: tuple = ()

    kind = "waypoints"

    def __post_init__(self):
        _check_model_and_state(self)
        w = np.asarray(self.waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 1:
            raise ParameterError("WaypointsProblem", "waypoints", f"waypoints must be a list of points [[x1, y1], [x2, y2], ...] (got shape {list(w.shape)})")
        if not np.all(np.isfinite(w)):
            raise ParameterError("WaypointsProblem", "waypoints", "waypoints must be finite numbers; give [[x1, y1], [x2, y2], ...]")
        object.__setattr__(self, "waypoints", w)
        _check_weights_and_tolerance(self)
        lo, hi = _pair("WaypointsProblem", "duration_bounds", self.duration_bounds)
        if lo <= 0:
            raise ParameterError("WaypointsProblem", "duration_bounds", f"duration_bounds = [{lo}, {hi}]: the lower bound on a phase's duration must be > 0")
        object.__setattr__(self, "duration_bounds", (lo, hi))
        weight = float(self.waypoint_weight)
        if not np.isfinite(weight) or weight <= 0:
            raise ParameterError("WaypointsProblem", "waypoint_weight", f"waypoint_weight = {self.waypoint_weight} must be a finite number > 0 (the weight of the waypoint misses)")
        object.__setattr__(self, "waypoint_weight", weight)
        if not isinstance(self.controls, ControlBounds):
            raise TypeError("controls must be an ocp.ControlBounds")

    @property
    def phases(self) -> int:
        """P, the number of waypoints (one phase each)."""
        return int(self.waypoints.shape[0])

    @property
    def target(self) -> np.ndarray:
        """The last waypoint (where the herd ends)."""
        return self.waypoints[-1]

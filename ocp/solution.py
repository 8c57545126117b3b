"""The result of a solve: trajectory, controls, cost terms, solver status, verification."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from models import PiecewiseSchedule, Trajectory, advance, simulate
from models import final_error as _final_error, miss as _miss

from . import outcome

__all__ = ["Solution", "ACTIVE_TOLERANCE", "near_bound"]

# Relative distance under which a variable counts as at its bound.
ACTIVE_TOLERANCE = 1e-4  # interior-point iterates stop about tol-scaled short of a bound


def near_bound(gap: float, scale: float) -> bool:
    """A value ``gap`` short of its bound counts as at it (relative to ``max(1, |scale|)``): gbr's one rule for active bounds."""
    return gap <= ACTIVE_TOLERANCE * max(1.0, abs(scale))


@dataclass
class Solution:
    """An optimal (or last) iterate of a transcribed problem.

    Attributes
    ----------
    problem, method : what was solved, and how
    times : (K+1,) array, physical node times (a waypoints problem: P K + 1, phase p's K intervals of length T_p / K)
    states : (K+1, n_states) array, the solution's own states at the nodes
    kappa_p, kappa_c : (K+1, M) arrays; row k acts on [t_k, t_{k+1}), the last row repeats the last interval's
    final_time : float (a waypoints problem: the total time T_1 + ... + T_P)
    cost : dict, the cost terms as they enter J (``total`` and guidance ``terminal``/``running``/``time``,
        stabilisation ``evaders``/``state``/``running`` or waypoints ``waypoints``/``running``/``time``)
    running_unweighted : float, (1/M) sum_j int kappa_c_j^2 dt (the paper's "running cost")
    status : str, the solver's own word; the verdicts :attr:`accepted` (``success``), :attr:`converged`, :attr:`verified`
        are :mod:`ocp.outcome`'s
    iterations : int
    seconds : dict, ``build``, ``warm_start``, ``solve``, ``verify``
    verification : dict, ``max_position_error``: largest gap between the solution's positions and a
        re-simulation of its controls by CVODES, at the nodes (waypoints: also ``waypoint_misses``)
    warnings : list of str
    related : dict, other trajectories computed with this solve, by name (:func:`ocp.waypoints.solve_waypoints`:
        ``"off-bang-off"``, the paper's chain, and ``"multiphase"``, this solution's controls re-simulated densely)

    A waypoints solution also has :attr:`arrival_times`, :attr:`durations`, :attr:`own_misses`
    (in its own states) and :attr:`waypoint_misses` (in the CVODES re-simulation).
    """

    problem: object
    method: object
    times: np.ndarray
    states: np.ndarray
    kappa_p: np.ndarray
    kappa_c: np.ndarray
    final_time: float
    cost: dict
    running_unweighted: float
    status: str
    iterations: int
    seconds: dict
    verification: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    warm_start: dict = field(default_factory=dict)
    raw: dict = field(default_factory=dict, repr=False)
    related: dict = field(default_factory=dict, repr=False)

    @property
    def accepted(self) -> bool:
        """IPOPT ended at a solution, at the requested or the acceptable level (:func:`ocp.outcome.accepted`)."""
        return outcome.accepted(self.status)

    @property
    def success(self) -> bool:
        """The same as :attr:`accepted` (summary.json's ``success``)."""
        return self.accepted

    @property
    def converged(self) -> bool:
        """IPOPT met the requested tolerance (:func:`ocp.outcome.converged`)."""
        return outcome.converged(self.status)

    @property
    def verified(self) -> bool:
        """The controls reproduce the states: a re-simulation from x0 stays within ``verification["tolerance"]``
        (``SolverOptions.verify_tolerance``) of them (:func:`ocp.outcome.verified`)."""
        return outcome.verified(self.verification)

    def __repr__(self) -> str:
        M, N = self.model.n_drivers, self.model.n_evaders
        name = "" if self.problem.name == self.problem.kind else f"{self.problem.name} "  # an unnamed problem is named by its kind
        return (f"<Solution {name}{M}x{N} {self.problem.kind}: {self.status}, {self.iterations} iterations, "
                f"J {self.cost.get('total', float('nan')):.6g}, t_f {self.final_time:.6g}, "
                f"{'verified' if self.verified else 'not verified'}>")

    @property
    def model(self):
        return self.problem.model

    @property
    def layout(self):
        return self.model.layout

    def schedule(self) -> PiecewiseSchedule:
        """The optimal controls as a piecewise-constant schedule."""
        return PiecewiseSchedule(self.times, self.kappa_p[:-1].T, self.kappa_c[:-1].T)

    def trajectory(self) -> Trajectory:
        """The solution's own states and controls at the nodes; on a finer grid, :meth:`dense`."""
        return Trajectory(self.times, self.states, self.kappa_p, self.kappa_c, self.model, resample_fn=self.dense)

    def dense(self, times) -> Trajectory:
        """The solution between its nodes: each time reached by simulating from the node before it.

        Unlike :meth:`sample` (one simulation from x0), this follows the
        solution's own states even where the optimal trajectory is unstable and
        an open-loop re-simulation drifts away from it (Figure 12).
        """
        times = np.asarray(times, float)
        rows = np.clip(np.searchsorted(self.times, times, side="right") - 1, 0, len(self.times) - 1)  # the control row at each time
        k = np.minimum(rows, len(self.times) - 2)  # the interval to simulate from (t_f: the last one, to its end)
        states = advance(self.model, self.states[k], times - self.times[k], self.kappa_p[k], self.kappa_c[k])
        at_node = np.isclose(times, self.times[k], rtol=0, atol=1e-12)
        states[at_node] = self.states[k[at_node]]
        return Trajectory(times, states, self.kappa_p[rows], self.kappa_c[rows], self.model)

    def sample(self, times) -> Trajectory:
        """Re-simulate the optimal controls with the adaptive integrator on any grid in [0, t_f]."""
        return simulate(self.model, self.problem.x0, self.schedule(), self.final_time, times=np.asarray(times, float))

    def resimulate(self) -> Trajectory:
        return self.sample(self.times)

    def priced_by(self, problem) -> dict:
        """This solution's controls, re-simulated from x0, priced by another ``problem``'s cost (the same model and x0:
        e.g. the printed cost of a solve with ``driver_terms = "sum"``), :func:`ocp.evaluation.price_controls`."""
        from .evaluation import price_controls

        return price_controls(problem, self.times, self.kappa_p, self.kappa_c)

    # ------------------------------------------------------------------ waypoints

    @property
    def phase_ends(self) -> np.ndarray | None:
        """Node indices of the phase ends (``K, 2K, ..., P K``) of a waypoints solution; None for the other kinds."""
        if self.problem.kind != "waypoints":
            return None
        return int(self.method.intervals) * np.arange(1, self.problem.phases + 1)

    @property
    def arrival_times(self) -> np.ndarray | None:
        """(P,) times of the phase ends, T_1 + ... + T_p (waypoints; else None)."""
        ends = self.phase_ends
        return None if ends is None else self.times[ends]

    @property
    def durations(self) -> np.ndarray | None:
        """(P,) phase durations T_p (waypoints; else None)."""
        arrivals = self.arrival_times
        return None if arrivals is None else np.diff(np.concatenate([[0.0], arrivals]))

    @property
    def own_misses(self) -> np.ndarray | None:
        """(P,) distance of the evaders' barycenter to each waypoint at its arrival, in the solution's own states."""
        ends = self.phase_ends
        if ends is None:
            return None
        return np.linalg.norm(self.layout.evader_positions(self.states[ends]).mean(axis=1) - self.problem.waypoints, axis=1)

    @property
    def waypoint_misses(self) -> np.ndarray | None:
        """(P,) the same distances in the CVODES re-simulation of the controls (:func:`ocp.engine.verify`); NaN before it."""
        if self.phase_ends is None:
            return None
        return np.asarray(self.verification.get("waypoint_misses", [np.nan] * self.problem.phases), float)

    # ------------------------------------------------------------------ the end

    @property
    def evaders_final(self) -> np.ndarray:
        return self.layout.evader_positions(self.states[-1])

    @property
    def drivers_final(self) -> np.ndarray:
        return self.layout.driver_positions(self.states[-1])

    @property
    def miss(self) -> float:
        """Largest evader distance to the target at t_f; waypoints: the largest of :attr:`own_misses`."""
        if self.phase_ends is not None:
            return float(np.max(self.own_misses))
        return _miss(self.evaders_final, self.problem.target)

    @property
    def final_error(self) -> float:
        """(1/N) sum_i |u_ei(t_f) - u_f|^2, the terminal term of OCP0: the paper's "final position error"
        (its Figure 11 numbers fit this squared reading, not the distance; results/README.md)."""
        return _final_error(self.evaders_final, self.problem.target)

    @property
    def reached(self) -> bool:
        return outcome.reached(self.miss, self.problem.reach_tolerance)

    def active_bounds(self) -> dict:
        """Which bounds the solution touches: t_f (lower/upper/None) and the fraction of control intervals at each bound.

        Waypoints: ``durations``, lower/upper/None per phase (``final_time`` None: the total is not bounded itself)."""
        out = {}
        if self.phase_ends is not None:
            lo, hi = self.problem.duration_bounds
            out["final_time"] = None
            out["durations"] = ["upper" if near_bound(hi - T, hi) else "lower" if near_bound(T - lo, hi) else None for T in self.durations]
        elif getattr(self.problem.horizon, "free", False):
            h = self.problem.horizon
            lo, hi = h.bounds
            T = self.final_time
            out["final_time"] = "upper" if near_bound(hi - T, hi) else "lower" if near_bound(T - lo, hi) else None
        else:
            out["final_time"] = "fixed"
        for name, masks in self._at_bounds().items():
            out[name] = {"fixed": True} if masks is None else {where: float(np.mean(mask)) for where, mask in masks.items()}
        return out

    def _at_bounds(self) -> dict:
        """Per control, which intervals sit at its lower and at its upper bound (boolean (K, M) masks), or None when its
        bounds are equal (a fixed control)."""
        out = {}
        for name, values, (lo, hi) in (("kappa_p", self.kappa_p[:-1], self.problem.controls.pursuit),
                                       ("kappa_c", self.kappa_c[:-1], self.problem.controls.circumvention)):
            span = hi - lo
            out[name] = None if span <= 0 else {"lower": near_bound(values - lo, span), "upper": near_bound(hi - values, span)}
        return out

    def arcs(self) -> dict:
        """The switching structure: per control and driver, the arcs ``[t_start, t_end, where]`` on which the control
        sits at its ``"lower"`` or ``"upper"`` bound or ``"between"`` them (consecutive intervals merged; the
        bounds' tolerance is :meth:`active_bounds`'s).  A fixed control has no arcs."""
        out = {}
        times = np.asarray(self.times, float)
        for name, masks in self._at_bounds().items():
            if masks is None:
                continue
            where = np.where(masks["lower"], "lower", np.where(masks["upper"], "upper", "between"))
            drivers = []
            for column in np.atleast_2d(where.T):
                arcs = []
                for i, label in enumerate(column):
                    if arcs and arcs[-1][2] == label:
                        arcs[-1][1] = float(times[i + 1])
                    else:
                        arcs.append([float(times[i]), float(times[i + 1]), str(label)])
                drivers.append(arcs)
            out[name] = drivers
        return out

    def time_bound_notes(self) -> list:
        """Warnings for time variables at a bound: a free t_f, or waypoint phase durations."""
        bounds = self.active_bounds()
        if self.phase_ends is not None:
            at = [f"T_{p + 1} = {T:.6g} ({b})" for p, (T, b) in enumerate(zip(self.durations, bounds["durations"])) if b]
            return [f"phase durations at their bounds {self.problem.duration_bounds}: {', '.join(at)}"] if at else []
        if getattr(self.problem.horizon, "free", False) and bounds.get("final_time") in ("lower", "upper"):
            return [f"t_f = {self.final_time:.6g} is at its {bounds['final_time']} bound {self.problem.horizon.bounds}"]
        return []

    def max_abs(self, name: str = "kappa_c") -> float:
        return float(np.max(np.abs(getattr(self, name)[:-1])))

    def mean_control(self, name: str = "kappa_c") -> list[float]:
        """Each driver's time average of a control over [0, t_f] (of kappa_c: its sign is the way the driver circles)."""
        dt = np.diff(np.asarray(self.times, float))
        values = np.atleast_2d(np.asarray(getattr(self, name), float)[:-1].T)
        return [float(v @ dt / dt.sum()) for v in values]

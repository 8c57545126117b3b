"""Warm starts: initial guesses that fill every NLP variable.

A warm start gives a final time and a control schedule; the solve turns the
schedule into one value per interval (its exact interval averages) and fills
the states at every node and collocation point by simulating those
piecewise-constant controls with the adaptive integrator, so the initial guess
is feasible up to the integration error.

* :class:`ConstantWarmStart` -- kappa_p = 1 and one constant kappa_c; when not
  given, ``(kappa_c, t_f)`` are found by a small NLP that puts the evaders'
  barycenter on the target (what the paper did with fmincon).
* :class:`OffBangOffWarmStart` -- kappa_c on over ``[t_on, t_off)``; ``t_off`` and
  ``t_f`` found by a small NLP when not given (the paper's Figure 3), with ``turns``
  extra rotations before the switch-off when asked.
* :class:`PiecewiseWarmStart` -- controls given by hand.
* :class:`FeedbackWarmStart` -- the feedback law of Section 5, run until its
  closest approach (:meth:`models.Trajectory.closest_approach`).
* :class:`SolutionWarmStart` -- a previous solution (any grid, any method).
* :class:`NoWarmStart` -- states held at the initial state, kappa_p = 1,
  kappa_c = 0: the naive guess, for comparison only.

A waypoints problem's warm start gives its P phase durations instead of a final
time: :class:`ocp.waypoints.WaypointWarmStart`, the paper's concatenated
off-bang-off control.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import casadi as ca
import numpy as np

from models import ConstantSchedule, FeedbackSchedule, HerdingFeedback, OffBangOffSchedule, PiecewiseSchedule, Trajectory, read_trajectory_csv, simulate
from models.rk4 import rk4_step

from .options import SolverOptions, nlpsol_options

__all__ = [
    "WarmStart",
    "ConstantWarmStart",
    "OffBangOffWarmStart",
    "PiecewiseWarmStart",
    "FeedbackWarmStart",
    "SolutionWarmStart",
    "NoWarmStart",
    "DetourWarmStart",
    "interval_averages",
    "grid_averages",
    "WarmStartError",
]

# Fixed-step RK4 steps per time unit for the small fitting NLPs (the fit is
# only a guess; the transcription refines it).
_STEPS_PER_TIME = 25
# IPOPT for those fits: a few unknowns, solved to a tight tolerance, quietly.
FIT_SOLVER = SolverOptions(max_iter=200, tol=1e-12)


class WarmStartError(ValueError):
    """A warm start could not be built (e.g. no constant control reaches the target)."""


def _rollout(model, n_steps: int) -> ca.Function:
    """``(x0, kappa_p, kappa_c, duration) -> states (nx, n_steps + 1)`` by fixed-step RK4, constant controls."""
    x, kp, kc = model.symbols()
    T = ca.SX.sym("T")
    # The step length T / n_steps inside the step's own SX, as the fits were tuned with.
    step = ca.Function("rk4", [x, kp, kc, T], [rk4_step(model.function(), x, kp, kc, T / n_steps)])
    xs = ca.MX.sym("x0", model.n_states)
    kpm, kcm, Tm = ca.MX.sym("kp", model.n_drivers), ca.MX.sym("kc", model.n_drivers), ca.MX.sym("T")
    acc = step.mapaccum("roll", n_steps)
    traj = acc(xs, ca.repmat(kpm, 1, n_steps), ca.repmat(kcm, 1, n_steps), Tm)
    return ca.Function("rollout", [xs, kpm, kcm, Tm], [ca.horzcat(xs, traj)])


def _barycenter(model, X):
    L = model.layout
    return sum(X[L.evader_position(i), :] for i in range(model.n_evaders)) / model.n_evaders


def _fit(objective_of, x_guess, lower, upper) -> np.ndarray:
    """Least-squares fit of a few parameters with IPOPT (quiet)."""
    p = ca.MX.sym("p", len(x_guess))
    solver = ca.nlpsol("fit", "ipopt", {"x": p, "f": objective_of(p)}, nlpsol_options(FIT_SOLVER)[0])
    sol = solver(x0=x_guess, lbx=lower, ubx=upper)
    return np.asarray(sol["x"]).ravel()


class WarmStart:
    """Interface: ``initial(problem) -> (final_time, schedule)``; ``simulated`` says whether states come from simulation.

    A solve first calls :meth:`for_solve` (a warm start that solves takes the solve's method and options) and
    :meth:`resolve` (a warm start that chooses among candidates does so, and returns what it chose); the
    warm start it ends with is the one whose ``initial`` and ``describe`` the solution records."""

    kind = "base"
    simulated = True

    def initial(self, problem):  # pragma: no cover - interface
        raise NotImplementedError

    def describe(self) -> dict:
        return {"kind": self.kind}

    def for_solve(self, method, solver, progress=None) -> "WarmStart":
        """This warm start as the solve by ``method`` with ``solver`` uses it: itself, unless it solves
        (:class:`ocp.multistart.MultiStartWarmStart` takes the outer solve's method, options and progress)."""
        return self

    def guide_states(self, problem, times, states):
        """The guess's states at ``times`` (rows), as simulated from the schedule; a warm start may move them (kept here)."""
        return states

    def resolve(self, problem) -> "WarmStart":
        """The warm start that gives this one's guess for ``problem``: itself, unless it chooses among candidates
        (:class:`ocp.multistart.MultiStartWarmStart` solves its starts and returns the chosen one, its record with it)."""
        return self

    def settle(self, solution):
        """What a solve from this warm start returns, given the solution it reached: that solution, unless the warm start
        holds a better one (:class:`ocp.multistart.ChosenStart`: the chosen start's own optimum)."""
        return solution


def final_time_in_bounds(problem, t: float, what: str) -> float:
    lo, hi = problem.horizon.bounds
    if problem.horizon.free:
        if not lo <= t <= hi:
            raise WarmStartError(f"{what}: its final time {t:.4g} is outside the t_f bounds [{lo:g}, {hi:g}]; widen the horizon's bounds or give the warm start a final_time")
        return t
    return problem.horizon.final_time


@dataclass(frozen=True)
class ConstantWarmStart(WarmStart):
    """kappa_p = 1 (or the upper pursuit bound) and constant kappa_c.

    Parameters
    ----------
    kappa_c : float or sequence (one per driver), optional
        When None, found with ``final_time`` by the barycenter fit.
    final_time : float, optional
    signs : sequence of +1 / -1 (one per driver), optional
        With a fitted ``kappa_c``: driver j gets ``signs[j] * kappa_c``.  For
        mirror-symmetric set-ups (Figure 10: one driver above the herd, one
        below), where the drivers must turn opposite ways; one common
        ``kappa_c`` turns both the same way and pushes the herd apart.
    """

    kappa_c: float | Sequence[float] | None = None
    final_time: float | None = None
    signs: Sequence[float] | None = None
    kind = "constant"

    def __post_init__(self):
        if self.signs is not None:
            if self.kappa_c is not None:
                raise ValueError("constant warm start: signs apply to a fitted kappa_c; give either kappa_c or signs")
            if not all(s in (1, -1) for s in self.signs):
                raise ValueError(f"constant warm start: signs = {list(self.signs)} must each be +1 or -1")
            object.__setattr__(self, "signs", tuple(int(s) for s in self.signs))

    def describe(self):
        out = {"kind": self.kind, "kappa_c": self.kappa_c, "final_time": self.final_time}
        if self.signs is not None:
            out["signs"] = list(self.signs)
        return out

    def _pattern(self, model) -> np.ndarray:
        """Per-driver multipliers of the fitted kappa_c."""
        if self.signs is None:
            return np.ones(model.n_drivers)
        if len(self.signs) != model.n_drivers:
            raise WarmStartError(f"constant warm start: signs has {len(self.signs)} entries for {model.n_drivers} driver(s); give one per driver")
        return np.asarray(self.signs, float)

    def fit(self, problem) -> tuple[float, float]:
        """``(kappa_c, t_f)`` that put the barycenter on the target with kappa_p fixed (scan, then IPOPT).

        With ``signs``, ``kappa_c`` is the common value c (driver j turns with ``signs[j] * c``).
        """
        model, x0 = problem.model, problem.x0
        kp_val = problem.controls.pursuit[1]
        lo_c, hi_c = problem.controls.circumvention
        bound = 0.98 * model.stability_bound(kp_val)
        if max(lo_c, -bound) <= min(hi_c, bound):  # bounds beyond the stability bound alone are all the problem allows
            lo_c, hi_c = max(lo_c, -bound), min(hi_c, bound)
        pattern = self._pattern(model)
        if self.kappa_c is None and -1 in pattern:
            # Driver j gets signs[j] * c: every one of them must lie within the bounds.
            lo_c, hi_c = max(lo_c, -hi_c), min(hi_c, -lo_c)  # [-a, a]
            if hi_c <= 0:
                raise WarmStartError("constant warm start: with signs of both kinds, c and -c must both lie within "
                                     f"the circumvention bounds {list(problem.controls.circumvention)}; widen them about 0 or drop signs")
        t_lo, t_hi = problem.horizon.bounds
        if not problem.horizon.free:
            t_lo = t_hi = problem.horizon.final_time
        if self.final_time is not None and problem.horizon.free:  # kappa_c for this final time, not the first pass's
            t_lo = t_hi = float(self.final_time)
        n = max(50, int(_STEPS_PER_TIME * t_hi))
        roll = _rollout(model, n)
        kp = np.full(model.n_drivers, kp_val)
        target = np.asarray(problem.target)
        times = np.linspace(0, t_hi, n + 1)
        ok = (times >= t_lo - 1e-12) & (times <= t_hi + 1e-12)
        candidates = np.linspace(lo_c, hi_c, 61) if self.kappa_c is None else [None]
        passes = []  # (distance, time, kappa_c) of each candidate's closest pass
        close = 0.05 * max(1.0, float(np.linalg.norm(target - np.asarray(_barycenter(model, x0[:, None])).ravel())))
        for kc in candidates:
            kcv = pattern * kc if kc is not None else np.broadcast_to(np.asarray(self.kappa_c, float), (model.n_drivers,))
            X = np.asarray(roll(x0, kp, kcv, t_hi))
            if not np.all(np.isfinite(X)):
                continue
            c = np.asarray(_barycenter(model, X)).T
            dist = np.where(ok, np.linalg.norm(c - target, axis=1), np.inf)
            # The first pass near the target, not a later one after more turns:
            # that is the short, cheap solution the paper starts from.
            near = np.flatnonzero(dist < close)
            k = int(near[0] + np.argmin(dist[near[0] : near[0] + max(1, n // 20)])) if near.size else int(np.argmin(dist))
            passes.append((dist[k], times[k], kcv[0] if kc is None else kc))
        near_passes = [p for p in passes if p[0] < close]
        best = min(near_passes, key=lambda p: p[1]) if near_passes else min(passes, default=(np.inf, None, None))
        best = (best[0], best[2], best[1])
        if best[1] is None:
            raise WarmStartError("constant warm start: every candidate control made the simulation fail; give the warm start's kappa_c and final_time")
        kc0, t0 = best[1], best[2]
        m = max(50, int(_STEPS_PER_TIME * max(t0, 1.0)))
        roll_m = _rollout(model, m)

        def miss(p):
            kcv = ca.DM(pattern) * p[0] if self.kappa_c is None else ca.DM(np.broadcast_to(np.asarray(self.kappa_c, float), (model.n_drivers,)))
            X = roll_m(x0, kp, kcv, p[1])
            return ca.sumsqr(_barycenter(model, X[:, -1]) - target)

        lower = [lo_c if self.kappa_c is None else kc0, t_lo]
        upper = [hi_c if self.kappa_c is None else kc0, t_hi]
        kc_fit, t_fit = _fit(miss, [kc0, t0], lower, upper)
        # IPOPT may relax a bound by ~1e-8; the fit is a guess, so keep it inside.
        return float(np.clip(kc_fit, lower[0], upper[0])), float(np.clip(t_fit, t_lo, t_hi))

    def initial(self, problem):
        model = problem.model
        kp_val = problem.controls.pursuit[1]
        if self.final_time is None:
            kc, tf = self.fit(problem)
        else:  # (a fixed horizon's own t_f wins in final_time_in_bounds)
            tf = float(self.final_time)
            kc = self.kappa_c if self.kappa_c is not None else self.fit(problem)[0]
        if self.signs is not None:
            kc = tuple(float(v) for v in self._pattern(model) * kc)
        return final_time_in_bounds(problem, tf, "constant warm start"), ConstantSchedule(kp_val, kc)


@dataclass(frozen=True)
class OffBangOffWarmStart(WarmStart):
    """kappa_c on over ``[t_on, t_off)``, kappa_p constant; ``t_off``, ``t_f`` fitted when not given.

    ``turns``: with a fitted ``t_off``, the fit's n-th family of switching times that land the
    barycenter on the target, by arrival (0: the earliest, the paper's; 1, 2: one or two more
    rotations of the driver about the herd before it lets go) -- other local optima to start from.
    """

    t_on: float = 2.0
    kappa_c: float = 1.0
    t_off: float | None = None
    final_time: float | None = None
    turns: int = 0
    kind = "off-bang-off"

    def __post_init__(self):
        if isinstance(self.turns, bool) or int(self.turns) != self.turns or self.turns < 0:
            raise ValueError(f"off-bang-off warm start: turns = {self.turns!r} must be an integer >= 0")

    def describe(self):
        out = {"kind": self.kind, "t_on": self.t_on, "kappa_c": self.kappa_c, "t_off": self.t_off, "final_time": self.final_time}
        if self.turns:
            out["turns"] = int(self.turns)
        return out

    def fit(self, problem) -> tuple[float, float]:
        """``(t_off, t_f)`` minimising the barycenter's miss (scan over t_off, then IPOPT)."""
        return fit_off_bang_off(problem.model, problem.x0, problem.target, self.t_on, self.kappa_c, problem.controls.pursuit[1], problem.horizon.bounds,
                                int(self.turns))

    def initial(self, problem):
        kp_val = problem.controls.pursuit[1]
        if self.t_off is None or self.final_time is None:
            t_off, tf = self.fit(problem)
            t_off = t_off if self.t_off is None else self.t_off
            tf = tf if self.final_time is None else self.final_time
        else:
            t_off, tf = self.t_off, self.final_time
        tf = final_time_in_bounds(problem, float(tf), "off-bang-off warm start")
        return tf, OffBangOffSchedule(self.t_on, min(t_off, tf), self.kappa_c, kp_val)


def fit_off_bang_off(model, x0, target, t_on, kappa_c, kappa_p=1.0, final_time_bounds=(0.5, 30.0), turns: int = 0) -> tuple[float, float]:
    """Switching-off time and final time of an off-bang-off control that bring the barycenter to ``target``.

    Returns ``(t_off, t_f)`` with ``t_on <= t_off <= t_f`` and ``t_f`` within the bounds.
    ``turns``: the switching times that come close form families (runs of neighbouring t_off,
    one per rotation of the driver before it lets go); 0 takes the family with the earliest
    arrival, ``n`` the one with the (n+1)-th earliest.
    """
    t_lo, t_hi = final_time_bounds
    target = np.asarray(target, float)
    kp = np.full(model.n_drivers, kappa_p)
    on = np.full(model.n_drivers, kappa_c)
    off = np.zeros(model.n_drivers)
    if t_on >= t_hi:
        raise WarmStartError(f"off-bang-off: t_on = {t_on} is past the largest final time {t_hi}")
    n1 = max(10, int(_STEPS_PER_TIME * t_on))
    x_on = np.asarray(_rollout(model, n1)(x0, kp, off, t_on))[:, -1] if t_on > 0 else np.asarray(x0, float)
    span = t_hi - t_on
    n2 = max(50, int(_STEPS_PER_TIME * span))
    X2 = np.asarray(_rollout(model, n2)(x_on, kp, on, span))
    t_offs = t_on + np.linspace(0, span, n2 + 1)
    roll3 = _rollout(model, n2)
    close = 0.05 * max(1.0, float(np.linalg.norm(target - np.asarray(_barycenter(model, np.asarray(x0, float)[:, None])).ravel())))
    passes = []  # (distance, t_off, t_f) of each candidate's closest pass
    for k in range(0, n2 + 1, max(1, n2 // 240)):
        rest = t_hi - t_offs[k]
        if rest <= 0:
            continue
        X3 = np.asarray(roll3(X2[:, k], kp, off, rest))
        if not np.all(np.isfinite(X3)):
            continue
        times = t_offs[k] + np.linspace(0, rest, n2 + 1)
        dist = np.linalg.norm(np.asarray(_barycenter(model, X3)).T - target, axis=1)
        dist[times < t_lo] = np.inf
        j = int(np.argmin(dist))
        passes.append((dist[j], t_offs[k], times[j], k))
    # The earliest final time among the passes that come close: fewer turns, as in the paper.
    near_passes = [p for p in passes if p[0] < close]
    if turns:
        best = _nth_family(near_passes, max(1, n2 // 240), turns)
    else:
        best = min(near_passes, key=lambda p: p[2]) if near_passes else min(passes, default=(np.inf, None, None))
    if best[1] is None:
        raise WarmStartError("off-bang-off warm start: no switching time gave a finite simulation; give t_off and final_time")
    t_off0, tf0 = best[1], best[2]
    m2 = max(20, int(_STEPS_PER_TIME * max(t_off0 - t_on, 0.5)))
    m3 = max(20, int(_STEPS_PER_TIME * max(tf0 - t_off0, 0.5)))
    r2, r3 = _rollout(model, m2), _rollout(model, m3)

    def miss(p):
        X2 = r2(x_on, kp, on, p[0])
        X3 = r3(X2[:, -1], kp, off, p[1])
        return ca.sumsqr(_barycenter(model, X3[:, -1]) - target)

    d2, d3 = _fit(miss, [t_off0 - t_on, tf0 - t_off0], [0.0, 0.0], [t_hi - t_on, t_hi - t_on])
    # IPOPT may relax the zero bounds by ~1e-8; a negative duration is no schedule.
    d2, d3 = max(d2, 0.0), max(d3, 0.0)
    t_off, tf = t_on + d2, t_on + d2 + d3
    if tf < t_lo or tf > t_hi:
        t_off, tf = t_off0, tf0
    return float(t_off), float(tf)


def _nth_family(near_passes, step: int, turns: int):
    """The earliest-arriving pass of the ``turns``-th family (by arrival) of close passes; a family is a
    run of switching times one scan step apart."""
    families, run = [], []
    for p in near_passes:  # in scan order (increasing t_off)
        if run and p[3] - run[-1][3] > step:
            families.append(run)
            run = []
        run.append(p)
    if run:
        families.append(run)
    firsts = sorted((min(f, key=lambda p: p[2]) for f in families), key=lambda p: p[2])
    if turns >= len(firsts):
        raise WarmStartError(f"off-bang-off warm start: turns = {turns}, but only {len(firsts)} famil{'y' if len(firsts) == 1 else 'ies'} of "
                             "switching times bring the barycenter to the target within the t_f bounds; ask for fewer turns or widen the horizon's bounds")
    return firsts[turns]


@dataclass(frozen=True)
class PiecewiseWarmStart(WarmStart):
    """Controls by hand: value k on ``[times[k], times[k+1])``; the final time is ``times[-1]``."""

    times: Sequence[float]
    kappa_p: Sequence
    kappa_c: Sequence
    kind = "piecewise"

    def describe(self):
        return {"kind": self.kind, "times": list(map(float, self.times)), "kappa_p": np.asarray(self.kappa_p).tolist(), "kappa_c": np.asarray(self.kappa_c).tolist()}

    def initial(self, problem):
        schedule = PiecewiseSchedule(self.times, self.kappa_p, self.kappa_c)
        schedule.segments(problem.model.n_drivers, float(self.times[-1]))  # shape check now
        return final_time_in_bounds(problem, float(self.times[-1]), "piecewise warm start"), schedule


@dataclass(frozen=True)
class FeedbackWarmStart(WarmStart):
    """The feedback law of Section 5 (gain kappa_bar_c, optional release thresholds).

    Without ``final_time``, the run stops at the closest approach of the
    barycenter to the target within the t_f bounds.
    """

    gain: float = 3.0
    release: tuple[float, float] | None = None
    final_time: float | None = None
    kind = "feedback"

    def describe(self):
        return {"kind": self.kind, "gain": self.gain, "release": None if self.release is None else list(self.release), "final_time": self.final_time}

    def initial(self, problem):
        law = HerdingFeedback(tuple(problem.target), gain=self.gain, release=self.release, kappa_p=problem.controls.pursuit[1])
        lo, hi = problem.horizon.bounds
        if self.final_time is not None:
            tf = float(self.final_time)
        elif not problem.horizon.free:
            tf = problem.horizon.final_time
        else:
            traj = simulate(problem.model, problem.x0, FeedbackSchedule(law), hi, samples=int(100 * hi) + 1)
            # gbr's one rule for the arrival (models.Trajectory.closest_approach), among the times t_f may take.
            keep = traj.times >= lo
            within = Trajectory(traj.times[keep], traj.states[keep], traj.kappa_p[keep], traj.kappa_c[keep], traj.model)
            tf = float(within.closest_approach(problem.target, problem.reach_tolerance)["time"])
        return final_time_in_bounds(problem, tf, "feedback warm start"), FeedbackSchedule(law)


@dataclass(frozen=True)
class SolutionWarmStart(WarmStart):
    """A previous solution's controls and final time, onto this method's grid.

    ``source`` is a :class:`ocp.solution.Solution` or a path to its ``trajectory.csv``; for a
    waypoints problem, a waypoints Solution (its phase durations too).
    """

    source: object
    kind = "solution"

    def describe(self):
        return {"kind": self.kind, "path": str(self.source) if not hasattr(self.source, "times") else "<solution>"}

    def initial(self, problem):
        M = problem.model.n_drivers
        if hasattr(self.source, "times"):
            times, kp, kc = self.source.times, self.source.kappa_p, self.source.kappa_c
        else:
            cols = read_trajectory_csv(self.source)
            times = cols["t"]
            try:
                kp = np.column_stack([cols[f"kappa_p{j}"] for j in range(1, M + 1)])
                kc = np.column_stack([cols[f"kappa_c{j}"] for j in range(1, M + 1)])
            except KeyError:
                raise WarmStartError(f"warm start {self.source}: its columns do not match {M} driver(s)") from None
        times = np.asarray(times, float)
        schedule = PiecewiseSchedule(times, np.asarray(kp)[:-1].T, np.asarray(kc)[:-1].T)
        if problem.kind == "waypoints":  # the time variables are the phase durations: the source's own
            durations = getattr(self.source, "durations", None)
            if durations is None or len(durations) != problem.phases:
                raise WarmStartError(f"solution warm start: a waypoints problem ({problem.phases} phases) is warm-started from a "
                                     "waypoints Solution with as many phases (its trajectory.csv has no phase durations)")
            return np.clip(durations, *problem.duration_bounds), schedule
        tf = float(times[-1])
        if problem.horizon.free:
            lo, hi = problem.horizon.bounds
            tf = min(max(tf, lo), hi)
        return final_time_in_bounds(problem, tf, "solution warm start"), schedule


@dataclass(frozen=True)
class NoWarmStart(WarmStart):
    """States held at the initial state, kappa_p at its upper bound, kappa_c = 0, t_f mid-bounds."""

    kind = "none"
    simulated = False

    def initial(self, problem):
        lo, hi = problem.horizon.bounds
        tf = 0.5 * (lo + hi) if problem.horizon.free else problem.horizon.final_time
        return tf, ConstantSchedule(problem.controls.pursuit[1], 0.0)


def interval_averages(schedule, model, x0, final_time: float, intervals: int) -> tuple[np.ndarray, np.ndarray]:
    """Average of each control over each of K equal intervals of [0, final_time]: arrays (M, K) (:func:`grid_averages`)."""
    return grid_averages(schedule, model, x0, np.linspace(0.0, final_time, int(intervals) + 1))


def grid_averages(schedule, model, x0, grid) -> tuple[np.ndarray, np.ndarray]:
    """Average of each control over each interval ``[grid[k], grid[k + 1]]`` of an increasing grid: arrays (M, K).

    Exact for constant, off-bang-off and piecewise schedules; for feedback, the
    controls are simulated on a 20-times finer grid and averaged per interval.
    """
    grid = np.asarray(grid, float)
    M, K = model.n_drivers, grid.size - 1
    final_time = float(grid[-1])
    segments = schedule.segments(M, final_time)
    if any(s.law is not None for s in segments):
        h = np.diff(grid)
        if np.allclose(h, h[0], rtol=1e-12, atol=0):
            fine = np.linspace(grid[0], final_time, 20 * K + 1)
        else:  # a phase grid: 20 points per interval
            fine = np.concatenate([np.linspace(grid[k], grid[k + 1], 21)[:-1] for k in range(K)] + [grid[-1:]])
        traj = simulate(model, x0, schedule, final_time, times=fine)
        kp = np.zeros((M, K))
        kc = np.zeros((M, K))
        for k in range(K):
            sel = (traj.times >= grid[k]) & (traj.times <= grid[k + 1])
            kp[:, k] = traj.kappa_p[sel].mean(axis=0)
            kc[:, k] = traj.kappa_c[sel].mean(axis=0)
        return kp, kc
    kp = np.zeros((M, K))
    kc = np.zeros((M, K))
    for s in segments:
        for k in range(K):
            overlap = min(s.t_end, grid[k + 1]) - max(s.t_start, grid[k])
            if overlap > 0:
                kp[:, k] += overlap * s.kappa_p
                kc[:, k] += overlap * s.kappa_c
    h = np.diff(grid)
    return kp / h, kc / h


@dataclass(frozen=True)
class DetourWarmStart(WarmStart):
    """``start``'s guess moved to pass every circular world obstacle on one ``side`` (+1: left of the way from the herd to
    the target, -1: right): each agent's position it applies to within twice the obstacle's radius of its centre and on
    the other side is mirrored across that way, and one inside the circle grown by ``clearance`` is moved onto it.

    An interior-point solve keeps the side of an obstacle its start leans to; a detour start on each side (the multi-start
    adds both, :func:`ocp.multistart.default_starts`) lets it find the optimum on either.  The controls are ``start``'s:
    the moved states are only a guess (collocation needs no consistent one).
    """

    start: WarmStart
    side: int = 1
    clearance: float = 0.05
    kind = "detour"

    def __post_init__(self):
        if self.side not in (1, -1):
            raise WarmStartError("DetourWarmStart", "side", f"side = {self.side!r} must be +1 (left) or -1 (right)")

    def describe(self) -> dict:
        return {"kind": self.kind, "side": "left" if self.side == 1 else "right", "start": self.start.describe()}

    def for_solve(self, method, solver, progress=None):
        return replace(self, start=self.start.for_solve(method, solver, progress))

    def resolve(self, problem):
        return replace(self, start=self.start.resolve(problem))

    def settle(self, solution):
        return self.start.settle(solution)

    def initial(self, problem):
        return self.start.initial(problem)

    def guide_states(self, problem, times, states):
        from .world import Circle

        states = self.start.guide_states(problem, times, np.array(states, float))
        L = problem.model.layout
        start = L.evader_positions(problem.x0).mean(axis=0)
        way = np.asarray(problem.target, float) - start
        way = way / max(np.linalg.norm(way), 1e-12)
        left = np.array([-way[1], way[0]])
        for term in problem.terms:
            o = term.source
            if o is None or not isinstance(getattr(o, "shape", None), Circle):
                continue
            c, R = np.asarray(o.shape.center), o.shape.radius + o.clearance + self.clearance
            agents = ([] if o.agents == "evaders" else list(range(problem.model.n_drivers))) + \
                ([] if o.agents == "drivers" else [problem.model.n_drivers + i for i in range(problem.model.n_evaders)])
            for a in agents:
                rows = L.position(a)
                off = states[:, rows] - c
                near = np.linalg.norm(off, axis=1) < 2 * R
                if not near.any():
                    continue
                d = off[near]
                wrong = np.sign(d @ left) != self.side
                d[wrong] -= 2 * (d[wrong] @ left)[:, None] * left  # mirrored across the way through the centre
                n = np.linalg.norm(d, axis=1)
                d = np.where(n[:, None] > 1e-9, d / np.maximum(n, 1e-12)[:, None], self.side * left) * np.maximum(n, R)[:, None]
                states[np.flatnonzero(near)[:, None], np.arange(rows.start, rows.stop)[None, :]] = c + d
        return states

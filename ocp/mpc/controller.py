"""The receding-horizon controller, stepped by its user: ``controller.step(measurement, t) -> controls``.

The plant is the user's own (a robot, a simulator, :class:`models.Plant`): each step they measure it,
ask the controller what to apply until the next step, and apply it.  :func:`ocp.mpc.run_mpc` is this
loop around a :class:`models.Plant`.

* **One NLP for every step.**  The transcriptions fix the initial state only through the bounds of the
  first node's states, and the final time only through the bounds of ``t_f``; so the IPOPT solver is
  built once (:func:`ocp.engine.build_solver`) and each step only changes those bounds and the initial
  guess.  (The grid's ``start_grading`` is resolved once, from the first state.)
* **Horizons.**  Guidance: the final time stays free and shrinks toward the target -- at time t the
  remaining time lies within ``[max(lo - t, step / 10), hi - t]`` for the problem's t_f bounds
  ``(lo, hi)``, and the cost is J of the remaining run (its constant parts dropped): without mismatch
  the loop reproduces the open-loop optimum (the principle of optimality).  Stabilisation:
  ``"receding"`` (the default) solves over a window ``[t, t + window]`` of fixed length (a quarter of
  the problem's horizon unless given, on the problem's grid spacing t_f / K), which keeps holding the
  herd for as long as the run lasts (``duration``, the problem's t_f unless given) and keeps every
  step's NLP a quarter of the open loop's; its closed-loop cost, over [0, duration], is the problem's J
  but no single OCP minimises it.  ``"shrinking"`` solves over ``[t, t_f]``: it reproduces the
  open-loop optimum without mismatch, number for number, at the price of solving the whole remaining
  problem every step.  The run ends when the remaining horizon is at most one step (shrinking: the rest
  of the plan is applied) or at ``duration`` (receding).
* **Warm start: the previous plan shifted by Δt.**  Controls are read off the previous plan at the
  midpoints of the new intervals; states (nodes and collocation points alike, through the
  transcription's own ``fill_states``) by cubic Hermite interpolation of its node states (positions
  with the velocities, velocities with the model's accelerations), plus the gap between the measured
  state and the plan's prediction, fading linearly to zero over the horizon.  Beyond the previous
  plan's end (receding) its last state and controls are held.  IPOPT starts at a small barrier, with
  the guess left on its active bounds (:data:`ocp.mpc.options.STEP_IPOPT`, unless ``solver.options`` gives them).
* **Fallback.**  A step whose solve is not accepted (:func:`ocp.outcome.accepted`; the iteration limit
  ``max_iter`` and the time limit ``step_time_limit`` included) is counted as failed, and the plant gets
  the last accepted plan's controls, shifted by the time since that plan was made; the next step
  warm-starts from it too.
* **The first plan** is a full :func:`ocp.solve` from the first measurement with the problem's own warm
  start (what would be computed before the herd is released); its time is reported apart from the steps'.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from models.trajectory import hermite

from .. import blas, outcome
from ..constraints import path_function
from ..engine import build_solver
from ..entry import recommended, solve
from ..options import SolverOptions, check_ipopt_options
from ..tuning import problem_defaults
from ..transcription.nlp import positions
from .options import MPCError, MPCOptions, STEP_IPOPT, default_options, receding_window

__all__ = ["Controller", "StepControls", "Plan"]


@dataclass
class Plan:
    """A solved (or shifted) plan in absolute time: node times (K + 1,), states (K + 1, n_x), controls (K, M)."""

    times: np.ndarray
    states: np.ndarray
    kappa_p: np.ndarray
    kappa_c: np.ndarray
    slopes0: np.ndarray  # state derivative at each interval's start (K, n_x), under its controls
    slopes1: np.ndarray  # ... and at its end

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def rows(self, ts) -> np.ndarray:
        """The interval each absolute time lies in (clipped to the plan: held before and after)."""
        return np.clip(np.searchsorted(self.times, ts, side="right") - 1, 0, len(self.kappa_p) - 1)

    def controls(self, a: float, b: float):
        """``(breaks, kappa_p, kappa_c)``: the plan's pieces over the absolute time span [a, b] (its last control held beyond its end)."""
        inner = self.times[(self.times > a + 1e-12) & (self.times < b - 1e-12)]
        breaks = np.concatenate([[a], inner, [b]])
        k = self.rows(breaks[:-1])
        return breaks, self.kappa_p[k], self.kappa_c[k]

    def states_at(self, ts) -> np.ndarray:
        """(n, n_x) states at absolute times: cubic Hermite in each interval; the end state held beyond the plan."""
        ts = np.clip(np.asarray(ts, float).ravel(), self.times[0], self.times[-1])
        k = self.rows(ts)
        h = self.times[k + 1] - self.times[k]
        s = (ts - self.times[k])[:, None]
        return hermite(self.states[k], self.states[k + 1], self.slopes0[k], self.slopes1[k], h[:, None], s)


@dataclass
class StepControls:
    """What to apply from a step's time on: piece k of the controls acts over ``[times[k], times[k + 1])`` (absolute times).

    ``last``: the run ends at ``times[-1]``.  ``status``, ``iterations``, ``accepted``, ``solve_seconds``, ``warm_seconds``:
    the step's own solve (the first step's: the first plan's); ``applied``: from the new plan or a shifted earlier one.
    """

    times: np.ndarray
    kappa_p: np.ndarray
    kappa_c: np.ndarray
    last: bool
    status: str
    iterations: int
    accepted: bool
    solve_seconds: float
    warm_seconds: float
    applied: str


class Controller:
    """Receding-horizon control of ``problem`` (module docstring): ``step(measured, t)`` each Δt = ``options.step``.

    Parameters
    ----------
    problem : GuidanceProblem (free t_f) or StabilizationProblem, the controller's model and cost (its x0 is only
        the first plan's default start; each step starts at the measurement)
    method, warm_start, solver : as for :func:`ocp.solve` (the first plan's warm start; the others are shifted plans)
    options : MPCOptions (default :func:`ocp.mpc.options.default_options`)
    progress : ``progress(event, **info)``: ``"phase"`` (first solve, build, loop) and ``"step"`` (step, time, status)

    After each step, :attr:`steps` holds every step's record, :attr:`initial` the first plan's :class:`ocp.Solution`,
    :attr:`plan` the plan in force; :attr:`finished` is true once the run's end has been handed out.
    """

    def __init__(self, problem, method=None, solver: SolverOptions | None = None, options: MPCOptions | None = None, warm_start=None,
                 progress=None):
        if problem.kind not in ("guidance", "stabilization"):
            raise TypeError("the MPC controller needs a GuidanceProblem or a StabilizationProblem")
        rec = recommended(problem)
        self.method, self.solver, self.warm_start = method or rec[0], solver or rec[1], warm_start or rec[2]
        options = options or default_options(problem, self.method)
        stabilization = problem.kind == "stabilization"
        if options.horizon is None:
            options = replace(options, horizon="receding" if stabilization else "shrinking")
        if options.horizon == "receding" and not stabilization:
            raise ValueError('horizon = "receding" is for stabilisation; guidance shrinks its free t_f toward the target (use "shrinking")')
        if not stabilization and not problem.horizon.free:
            raise ValueError("the MPC of a guidance problem needs a free final time (Horizon(final_time=None)): its t_f shrinks toward the target")
        self.problem, self.options = problem, options
        self.report = progress or (lambda event, **info: None)
        self.plan: Plan | None = None
        self.initial = None
        self.steps: list = []
        self.finished = False
        self.build_seconds = self.initial_seconds = 0.0
        self._end_clock = None if not stabilization and problem.horizon.free else (
            options.duration or problem.horizon.final_time if options.horizon == "receding" else problem.horizon.final_time)

    # ------------------------------------------------------------------ the user's loop

    def step(self, measured, t: float) -> StepControls | None:
        """The controls to apply from ``t`` (the time since the problem's start) given the ``measured`` state; None when the run is over."""
        if self.finished:
            return None
        measured = np.asarray(measured, float).ravel()
        if self.plan is None:
            record = self._first_plan(measured)
        else:
            record = self._replan(measured, float(t))
            if record is None:
                self.finished = True
                return None
        options, plan = self.options, self.plan
        # The first step of the plan (all of it when at most a step is left), or up to the run's end.
        end = self._end_clock
        stop = plan.end if end is None else min(plan.end, end) if options.horizon == "shrinking" else end
        b = min(t + options.step, stop)
        last = b >= stop - 1e-9 or stop - b < 1e-6 * options.step
        if last:
            b = stop
        if b <= t + 1e-12:
            self.finished = True
            return None
        self.finished = last
        breaks, kp, kc = plan.controls(t, b)
        return StepControls(breaks, kp, kc, last, **record)

    # ------------------------------------------------------------------ the NLP

    def _first_plan(self, measured) -> dict:
        problem, options, method = self.problem, self.options, self.method
        self.report("phase", name="first solve")
        t0 = time.perf_counter()
        planned = replace(problem, x0=measured)
        if options.horizon == "receding":  # every plan, the first too, looks one window ahead, on the problem's grid spacing
            window = receding_window(problem, options)
            planned = replace(planned, final_time=window)
            method = method.with_intervals(max(1, round(int(method.intervals) * window / problem.final_time)))
        method = replace(method, start_grading=method.grading(planned))  # one grid for every step
        self.planned, self.window_method = planned, method
        initial = solve(planned, method, self.warm_start, self.solver)
        self.initial_seconds = time.perf_counter() - t0
        if not initial.accepted:
            raise MPCError(f"the first solve did not converge ({initial.status}); the loop needs a first plan: "
                           "solve the problem alone (gbr solve) and fix its warm start or method first")
        self.initial = initial
        self.report("phase", name="build")
        self._build(planned, method)
        self.plan = self.plan_of(initial.raw["w"], 0.0)
        self.report("phase", name="loop")
        return {"status": initial.status, "iterations": int(initial.iterations), "accepted": True, "solve_seconds": self.initial_seconds,
                "warm_seconds": 0.0, "applied": "first plan"}

    def _build(self, planned, method) -> None:
        options, solver = self.options, self.solver
        step_solver = replace(solver, max_iter=solver.max_iter if options.max_iter is None else options.max_iter,
                              time_limit=options.step_time_limit if options.step_time_limit is not None else solver.time_limit, verbose=False)
        check_ipopt_options(step_solver.options)
        t0 = time.perf_counter()
        self.tr = method.transcribe(planned)
        self.pos = positions(self.tr.variables)
        if "X" not in self.pos:  # the initial state must be the bounds of a variable, for one NLP to serve every step
            raise ValueError(f"mpc needs a transcription whose node states are NLP variables (collocation or multiple shooting), not {method.name}")
        self.nlp = build_solver(self.tr, step_solver, problem_defaults(planned) | STEP_IPOPT)
        # No back-off in the steps: the loop re-plans from each measurement, so a plan's dip between its constraint points lasts one
        # step at most, while a back-off the measured state already sits in would leave no feasible step (measured: fig7 with the pond).
        self.ubg = self.tr.ubg.copy()
        self.path = path_function(planned)
        self.build_seconds = time.perf_counter() - t0
        self.f = planned.model.function()
        self.K = int(method.intervals)

    def plan_of(self, w, start: float) -> Plan:
        """The plan of an NLP vector, its nodes shifted to absolute time ``start``."""
        blocks = self.tr.variables.unpack(w)
        times = start + self.tr.node_times(self.tr.durations(w))
        X = np.asarray(blocks["X"], float).T
        kp, kc = np.asarray(blocks["kappa_p"], float).T, np.asarray(blocks["kappa_c"], float).T
        fm = self.f.map(self.K)
        s0 = np.asarray(fm(X[:-1].T, kp.T, kc.T)).T
        s1 = np.asarray(fm(X[1:].T, kp.T, kc.T)).T
        return Plan(times, X, kp, kc, s0, s1)

    def _horizon(self, t: float):
        """``(warm-start horizon, (lower, upper) bounds of the NLP's t_f)`` at time t; None when the run is over."""
        problem, options, step = self.problem, self.options, self.options.step
        if problem.kind == "guidance":
            lo, hi = problem.horizon.bounds
            upper = hi - t
            lower = min(max(lo - t, step / 10.0), upper)
            if upper <= 0:
                return None
            return float(np.clip(self.plan.end - t, lower, upper)), (lower, upper)
        if options.horizon == "receding":
            window = receding_window(problem, options)
            return window, (window, window)
        rest = problem.horizon.final_time - t
        return (rest, (rest, rest)) if rest > 1e-9 else None

    def _replan(self, measured, t: float) -> dict | None:
        span = self._horizon(t)
        if span is None:
            return None
        plan = self.plan
        t1 = time.perf_counter()
        w0 = self.guess(plan, t, span[0], measured)
        lbx, ubx = self.bounds(measured, span[1])
        warm_s = time.perf_counter() - t1
        t1 = time.perf_counter()
        w, status, iterations = self.solve_nlp(w0, lbx, ubx)
        solve_s = time.perf_counter() - t1
        accepted = outcome.accepted(status) and bool(np.all(np.isfinite(w)))
        if accepted:
            self.plan = self.plan_of(w, t)
        record = {"status": status, "iterations": iterations, "accepted": accepted, "solve_seconds": solve_s, "warm_seconds": warm_s,
                  "applied": "new plan" if accepted else f"previous plan (made at t = {plan.times[0]:.6g}), shifted"}
        k = len(self.steps) + 1
        self.steps.append({"step": k, "time": t, "horizon": float(span[0]), **record})
        self.report("step", step=k, time=t, status=status, accepted=accepted)
        return record

    def guess(self, plan: Plan, t: float, horizon: float, measured) -> np.ndarray:
        """The previous plan shifted to start at ``t`` over ``horizon``, pulled onto the measured state (module docstring)."""
        tr = self.tr
        grids = tr.phase_grids(horizon)
        grid = grids[0]
        mid = t + 0.5 * (grid[:-1] + grid[1:])
        k = plan.rows(mid)
        gap = np.asarray(measured, float) - plan.states_at([t])[0]

        def states_at(ts):
            ts = np.ravel(ts)
            fade = np.clip(1.0 - ts / horizon, 0.0, 1.0)[:, None]
            return plan.states_at(t + ts) + fade * gap

        values = {"kappa_p": plan.kappa_p[k].T, "kappa_c": plan.kappa_c[k].T, tr.time_block: np.reshape(horizon, tr.variables.shape(tr.time_block))}
        values.update(tr.fill_states(states_at, grids))
        return tr.variables.pack(values)

    def bounds(self, measured, t_bounds):
        """The step's variable bounds (the measured state, t_f's range) and constraint bounds: on the first interval a
        constraint is relaxed to what the measured state has (a plant's mismatch may have carried it past one) plus the
        verify tolerance, so the step stays feasible and steers back out (a row it cannot yet meet would make IPOPT fail)."""
        lbx, ubx = self.tr.variables.lower.copy(), self.tr.variables.upper.copy()
        first = self.pos["X"][:, 0]
        lbx[first] = ubx[first] = measured
        tf = self.pos[self.tr.time_block].ravel()
        lbx[tf], ubx[tf] = t_bounds
        self.tr.ubg[:] = self.ubg
        if self.path is not None:
            # The next instants are the measured state's: an agent heading into a constraint at its edge cannot turn at once
            # (the drivers act through two integrations), so the first interval may dip by what the plant is judged with.
            allowance = float(self.solver.verify_tolerance)
            M = self.problem.model.n_drivers
            g = np.asarray(self.path.fun(measured, np.zeros(M), np.zeros(M)), float).ravel()  # the controls do not enter a world's rows
            for stage in self.tr.stages:
                if stage.constraints is None or stage.intervals is None:
                    continue
                cols = np.flatnonzero(np.asarray(stage.intervals) == 0)
                per = stage.constraints.size
                for p in range(stage.points):
                    rows = stage.rows[stage.n_equalities + p * per + np.arange(per)][:, cols]
                    self.tr.ubg[rows] = np.maximum(self.tr.ubg[rows], np.maximum(g, 0.0)[:, None] + allowance)
        return lbx, ubx

    def solve_nlp(self, w0, lbx, ubx):
        """One IPOPT solve: ``(w, status, iterations)``.  (A seam for tests that make a step fail.)"""
        with blas.solve_threads():
            result = self.nlp(x0=w0, lbx=lbx, ubx=ubx, lbg=self.tr.lbg, ubg=self.tr.ubg)
        stats = self.nlp.stats()
        return np.asarray(result["x"]).ravel(), str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1))

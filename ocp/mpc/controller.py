"""The receding-horizon controller, stepped by its user: ``controller.step(measurement, t) -> controls``.

The plant is the user's own (a robot, a simulator, :class:`models.Plant`): each step they measure it,
ask the controller what to apply until the next step, and apply it.  :func:`ocp.mpc.run_mpc` is this
loop around a :class:`models.Plant`.

* **One NLP for every step** (:mod:`.steps`).  The transcriptions fix the initial state only through the
  bounds of the first node's states, and the final time only through the bounds of ``t_f``; so the IPOPT
  solver is built once (:func:`ocp.engine.build_solver`) and each step only changes those bounds and the
  initial guess.  In the reduced space (``SingleShooting``, a herd) the unknowns are the controls and t_f,
  and each step points the objective at the measured state.  (The grid's ``start_grading`` is resolved
  once, from the first state; the reduced space's substeps are the first plan's.)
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
  state and the plan's prediction, fading linearly to zero over the horizon (the reduced space needs only
  the controls).  Beyond the previous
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

from .. import outcome
from ..entry import recommended, solve
from ..methods import SingleShooting
from ..options import SolverOptions, check_ipopt_options
from ..tuning import problem_defaults
from .options import MPCError, MPCOptions, STEP_IPOPT, default_options, receding_window
from .steps import Plan, ReducedSteps, TranscribedSteps

__all__ = ["Controller", "StepControls", "Plan"]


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
        self._build(planned, initial.method if method.name == SingleShooting.name else method)  # the reduced space's refined substeps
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
        kind = ReducedSteps if method.name == SingleShooting.name else TranscribedSteps
        self.nlp = kind(planned, method, step_solver, problem_defaults(planned) | STEP_IPOPT, solver.verify_tolerance)
        self.build_seconds = time.perf_counter() - t0

    def plan_of(self, w, start: float) -> Plan:
        """The plan of an NLP vector, its nodes shifted to absolute time ``start``."""
        return self.nlp.plan_of(w, start)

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
        return self.nlp.guess(plan, t, horizon, measured)

    def bounds(self, measured, t_bounds):
        """The step's bounds: the measured state, t_f's range (and the world's rows, relaxed on the first interval)."""
        return self.nlp.bounds(measured, t_bounds)

    def solve_nlp(self, w0, lbx, ubx):
        """One IPOPT solve: ``(w, status, iterations)``.  (A seam for tests that make a step fail.)"""
        return self.nlp.solve(w0, lbx, ubx)

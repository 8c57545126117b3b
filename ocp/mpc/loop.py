"""Receding-horizon control (MPC): the loop closed around a plant that may differ from the model.

Every ``step`` (Δt) the controller measures the plant (:class:`models.Plant`), re-solves the
problem from the measured state, and applies the first Δt of the new plan's piecewise-constant
controls to the plant; then the clock moves on by Δt.

* **One NLP for every step.**  The transcriptions of :mod:`ocp.methods` fix the initial state only
  through the bounds of the first node's states, and the final time only through the bounds of
  ``t_f``; so the IPOPT solver is built once (:func:`ocp.engine.build_solver`) and each step only
  changes those bounds and the initial guess.  (The grid's ``start_grading`` is resolved once, from
  the first state.)
* **Horizons.**  Guidance: the final time stays free and shrinks toward the target -- at time t the
  remaining time lies within ``[max(lo - t, step / 10), hi - t]`` for the problem's t_f bounds
  ``(lo, hi)``, and the cost is J of the remaining run (its constant parts dropped): without mismatch
  the loop reproduces the open-loop optimum (the principle of optimality).  Stabilisation:
  ``"receding"`` (the default) solves over a window ``[t, t + window]`` of fixed length (a quarter of
  the problem's horizon unless given, on the problem's grid spacing t_f / K), which keeps holding the
  herd for as long as the run lasts (``duration``, the problem's t_f unless given) and keeps every
  step's NLP a quarter of the open loop's -- what makes it real-time (fig13: a median step solve of
  0.3 s against 1 s for the shrinking horizon at K = 100); its closed-loop cost, over [0, duration], is
  the problem's J but no single OCP minimises it.  ``"shrinking"`` solves over ``[t, t_f]``: it
  reproduces the open-loop optimum without mismatch, number for number, at the price of solving the
  whole remaining problem every step.  The run ends when the remaining horizon is at most one step
  (shrinking: the rest of the plan is applied) or at ``duration`` (receding).
* **Warm start: the previous plan shifted by Δt.**  Controls are read off the previous plan at the
  midpoints of the new intervals; states (nodes and collocation points alike, through the
  transcription's own ``fill_states``) by cubic Hermite interpolation of its node states (positions
  with the velocities, velocities with the model's accelerations), plus the gap between the measured
  state and the plan's prediction, fading linearly to zero over the horizon.  Beyond the previous
  plan's end (receding) its last state and controls are held.  IPOPT starts at a small barrier,
  with the guess left on its active bounds (:data:`STEP_IPOPT`, unless ``solver.options`` gives them).
* **Fallback.**  A step whose solve does not end in ``Solve_Succeeded`` or
  ``Solved_To_Acceptable_Level`` (the iteration limit ``max_iter``, the time limit
  ``step_time_limit`` included) is counted as failed, and the plant gets the last accepted plan's
  controls, shifted by the time since that plan was made; the next step warm-starts from it too.
* **The first plan** is a full :func:`ocp.solve` from the first measurement with the problem's own
  warm start (what would be computed before the herd is released); its time is reported apart from
  the steps'.

The summary's costs are those of the plant's trajectory (CVODES quadratures): guidance
``terminal`` (1/N) Σ|u_ei(t_end) − u_f|², ``running``, ``time`` = δ2 t_end; stabilisation
``evaders``, ``state``, ``running`` integrated over the run.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field, replace

import numpy as np

from models import Plant, SimulationError, Trajectory, final_error, miss

from .. import blas
from ..engine import build_solver
from ..costs import stage_cost_function
from ..problem import GuidanceProblem, StabilizationProblem
from ..solution import SUCCESS_STATUSES
from ..entry import recommended, solve
from ..options import SolverOptions, check_ipopt_options
from ..tuning import problem_defaults
from .options import MPCError, MPCOptions, RECEDING_WINDOW_FRACTION, ROWS_PER_STEP, STEP_IPOPT, DEFAULT_GUIDANCE_STEP

__all__ = ["MPCResult", "run_mpc", "run_open_loop", "closed_loop_cost", "time_to_target", "bench_mpc", "default_options", "receding_window", "summarise"]


@dataclass
class _Plan:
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
        u = ((ts - self.times[k]) / h)[:, None]
        h = h[:, None]
        x0, x1, d0, d1 = self.states[k], self.states[k + 1], self.slopes0[k], self.slopes1[k]
        return ((2 * u**3 - 3 * u**2 + 1) * x0 + (u**3 - 2 * u**2 + u) * h * d0 + (-2 * u**3 + 3 * u**2) * x1 + (u**3 - u**2) * h * d1)


@dataclass
class MPCResult:
    """What a loop did.

    trajectory : the plant's Trajectory (true states, applied controls)
    steps : one dict per step (``step``, ``time``, ``horizon``, ``status``, ``iterations``, ``solve_seconds``,
        ``warm_seconds``, ``accepted``, ``applied``)
    initial : the first plan's :class:`ocp.Solution`
    summary : the dict of :meth:`summarise` (summary.json's MPC keys)
    open_loop : the first plan applied unchanged to the same plant (a Trajectory), when asked for
    """

    trajectory: Trajectory
    steps: list
    initial: object
    summary: dict = field(default_factory=dict)
    open_loop: Trajectory | None = None
    integrals: np.ndarray | None = None


def _positions(tr) -> dict:
    n = tr.variables.vector.numel()
    return {name: np.rint(b).astype(np.int64) for name, b in tr.variables.unpack(np.arange(n, dtype=float)).items()}


class _Controller:
    """The NLP built once, solved from each measured state."""

    def __init__(self, problem, method, solver: SolverOptions, options: MPCOptions):
        self.problem, self.options = problem, options
        self.method = replace(method, start_grading=method.grading(problem))  # one grid for every step
        opts = dict(solver.options)
        for key, value in STEP_IPOPT.items():
            if key not in opts and f"ipopt.{key}" not in opts:
                opts[key] = value
        if options.step_time_limit is not None:
            opts["max_wall_time"] = options.step_time_limit
        step_solver = replace(solver, options=opts, max_iter=solver.max_iter if options.max_iter is None else options.max_iter, verbose=False)
        check_ipopt_options(step_solver.options)
        t0 = time.perf_counter()
        self.tr = self.method.transcribe(problem)
        self.nlp = build_solver(self.tr, step_solver, problem_defaults(problem))
        self.build_seconds = time.perf_counter() - t0
        self.pos = _positions(self.tr)
        if "X" not in self.pos:  # the initial state must be the bounds of a variable, for one NLP to serve every step
            raise ValueError(f"mpc needs a transcription whose node states are NLP variables (collocation or multiple shooting), "
                             f"not {self.method.name}; set method.transcription accordingly")
        self.f = problem.model.function()
        self.K = int(self.method.intervals)

    def plan_of(self, w, start: float) -> _Plan:
        """The plan of an NLP vector, its nodes shifted to absolute time ``start``."""
        blocks = self.tr.variables.unpack(w)
        times = start + self.tr.node_times(self.tr.durations(w))
        X = np.asarray(blocks["X"], float).T
        kp, kc = np.asarray(blocks["kappa_p"], float).T, np.asarray(blocks["kappa_c"], float).T
        fm = self.f.map(self.K)
        s0 = np.asarray(fm(X[:-1].T, kp.T, kc.T)).T
        s1 = np.asarray(fm(X[1:].T, kp.T, kc.T)).T
        return _Plan(times, X, kp, kc, s0, s1)

    def guess(self, plan: _Plan, t: float, horizon: float, measured) -> np.ndarray:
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
        lbx, ubx = self.tr.variables.lower.copy(), self.tr.variables.upper.copy()
        first = self.pos["X"][:, 0]
        lbx[first] = ubx[first] = measured
        tf = self.pos[self.tr.time_block].ravel()
        lbx[tf], ubx[tf] = t_bounds
        return lbx, ubx

    def solve_nlp(self, w0, lbx, ubx):
        """One IPOPT solve: ``(w, status, iterations)``.  (A seam for tests that make a step fail.)"""
        with blas.solve_threads():
            result = self.nlp(x0=w0, lbx=lbx, ubx=ubx, lbg=self.tr.lbg, ubg=self.tr.ubg)
        stats = self.nlp.stats()
        return np.asarray(result["x"]).ravel(), str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1))


def _horizon(problem, options: MPCOptions, t: float, plan: _Plan):
    """``(warm-start horizon, (lower, upper) bounds of the NLP's t_f)`` at time t; None when the run is over."""
    step = options.step
    if isinstance(problem, GuidanceProblem) and problem.horizon.free:
        lo, hi = problem.horizon.bounds
        upper = hi - t
        lower = min(max(lo - t, step / 10.0), upper)
        if upper <= 0:
            return None
        return float(np.clip(plan.end - t, lower, upper)), (lower, upper)
    if options.horizon == "receding":
        window = receding_window(problem, options)
        return window, (window, window)
    rest = problem.horizon.final_time - t
    return (rest, (rest, rest)) if rest > 1e-9 else None


def receding_window(problem, options: MPCOptions) -> float:
    """The receding horizon's length: ``options.window``, by default a quarter of the problem's final time."""
    return options.window or problem.final_time / RECEDING_WINDOW_FRACTION


def _quadrature(problem):
    return stage_cost_function(problem) if isinstance(problem, StabilizationProblem) else None


def _end_time(problem, options: MPCOptions) -> float | None:
    """When a run ends by the clock (receding: ``duration``; fixed horizons: t_f); None for a free t_f."""
    if isinstance(problem, GuidanceProblem) and problem.horizon.free:
        return None
    if options.horizon == "receding":
        return options.duration or problem.horizon.final_time
    return problem.horizon.final_time


def run_mpc(problem, plant: Plant | None = None, options: MPCOptions | None = None, method=None, warm_start=None, solver=None,
            open_loop: bool = True, progress=None) -> MPCResult:
    """Close the loop: re-solve ``problem`` every ``options.step`` from the plant's measured state (module docstring).

    Parameters
    ----------
    problem : GuidanceProblem or StabilizationProblem (the controller's model and cost)
    plant : models.Plant (default: the problem's own model, noiseless -- no mismatch)
    options : MPCOptions (default :func:`default_options`: guidance steps of 0.1 on a shrinking t_f, stabilisation steps of
        one interval of the grid on a receding window of a quarter of the horizon)
    method, warm_start, solver : as for :func:`ocp.solve` (the first plan's warm start; the others are shifted plans)
    open_loop : also apply the open-loop plan of the whole problem unchanged to the same plant (same noise draws), for comparison
    progress : ``progress(event, **info)``: ``"phase"`` (first solve, build, loop) and ``"step"`` (step, time, status)

    Returns
    -------
    MPCResult
    """
    if not isinstance(problem, (GuidanceProblem, StabilizationProblem)):
        raise TypeError("run_mpc needs a GuidanceProblem or a StabilizationProblem")
    rec = recommended(problem)
    method, solver, warm_start = method or rec[0], solver or rec[1], warm_start or rec[2]
    if options is None:
        options = default_options(problem, method)
    if options.horizon is None:
        options = replace(options, horizon="receding" if isinstance(problem, StabilizationProblem) else "shrinking")
    if options.horizon == "receding" and not isinstance(problem, StabilizationProblem):
        raise ValueError('mpc.horizon = "receding" is for stabilisation; guidance shrinks its free t_f toward the target (use "shrinking")')
    if isinstance(problem, GuidanceProblem) and not problem.horizon.free:
        raise ValueError("mpc of a guidance problem needs a free final time (horizon.final_time = \"free\"): its t_f shrinks toward the target")
    plant = plant or Plant(problem.model)
    _check_plant(problem, plant)
    report = progress or (lambda event, **info: None)

    run = plant.start(problem.x0, _quadrature(problem))
    first = run.measure()
    report("phase", name="first solve")
    t0 = time.perf_counter()
    full = replace(problem, x0=first)
    planned, window_method = full, method
    if options.horizon == "receding":  # every plan, the first too, looks one window ahead, on the problem's grid spacing
        window = receding_window(problem, options)
        planned = replace(full, final_time=window)
        window_method = method.with_intervals(max(1, round(int(method.intervals) * window / problem.final_time)))
    window_method = replace(window_method, start_grading=window_method.grading(planned))
    initial = solve(planned, window_method, warm_start, solver)
    initial_seconds = time.perf_counter() - t0
    if not initial.success:
        raise MPCError(f"the first solve did not converge ({initial.status}); the loop needs a first plan: "
                       "solve the problem alone (gbr solve) and fix its warm start or method first")
    report("phase", name="build")
    ctl = _Controller(planned, window_method, solver, options)
    plan = ctl.plan_of(initial.raw["w"], 0.0)
    report("phase", name="loop")
    steps, t, k = [], 0.0, 0
    end_clock = _end_time(problem, options)
    while True:
        if k > 0:
            measured = run.measure()
            span = _horizon(problem, options, t, plan)
            if span is None:
                break
            t1 = time.perf_counter()
            w0 = ctl.guess(plan, t, span[0], measured)
            lbx, ubx = ctl.bounds(measured, span[1])
            warm_s = time.perf_counter() - t1
            t1 = time.perf_counter()
            w, status, iterations = ctl.solve_nlp(w0, lbx, ubx)
            solve_s = time.perf_counter() - t1
            accepted = status in SUCCESS_STATUSES and bool(np.all(np.isfinite(w)))
            if accepted:
                plan = ctl.plan_of(w, t)
            steps.append({"step": k, "time": t, "horizon": float(span[0]), "status": status, "iterations": iterations, "solve_seconds": solve_s,
                          "warm_seconds": warm_s, "accepted": accepted,
                          "applied": "new plan" if accepted else f"previous plan (made at t = {plan.times[0]:.6g}), shifted"})
            report("step", step=k, time=t, status=status, accepted=accepted)
        # Apply the first step of the plan (all of it when at most a step is left), or stop at the run's end.
        stop = plan.end if end_clock is None else min(plan.end, end_clock) if options.horizon == "shrinking" else end_clock
        b = min(t + options.step, stop)
        last = b >= stop - 1e-9 or stop - b < 1e-6 * options.step
        if last:
            b = stop
        if b <= t + 1e-12:
            break
        breaks, kp, kc = plan.controls(t, b)
        try:
            run.advance(breaks, kp, kc, max_row_spacing=options.step / ROWS_PER_STEP)
        except SimulationError as exc:
            raise MPCError(f"the plant's simulation failed at step {k} (t = {t:.4g}): {exc}") from None
        t, k = b, k + 1
        if last:
            break
    traj = run.trajectory()
    result = MPCResult(traj, steps, initial, integrals=run.integrals)
    result.summary = summarise(problem, result, options, plant, ctl.build_seconds, initial_seconds)
    if open_loop:
        # The open-loop plan of the whole problem (receding: solved apart, over the full horizon), applied unchanged to the plant.
        reference = initial if planned is full else solve(full, method, warm_start, solver)
        result.open_loop, integrals = run_open_loop(problem, plant, reference, options.step)
        result.summary["open_loop"] = _outcome(problem, result.open_loop, integrals) | {
            "plan_status": reference.status, "plan_cost": float(reference.cost["total"])}
    return result


def default_options(problem, method) -> MPCOptions:
    """Without an ``[mpc]`` table: guidance steps of 0.1 on a shrinking t_f; stabilisation steps of one interval of the
    problem's grid (t_f / K) on a receding window of a quarter of its horizon."""
    if isinstance(problem, GuidanceProblem):
        return MPCOptions(step=DEFAULT_GUIDANCE_STEP)
    return MPCOptions(step=problem.final_time / int(method.intervals), horizon="receding")


def _check_plant(problem, plant: Plant) -> None:
    a, b = problem.model, plant.model
    if (a.n_drivers, a.n_evaders) != (b.n_drivers, b.n_evaders):
        raise ValueError(f"the plant has {b.n_drivers} drivers and {b.n_evaders} evaders, the problem {a.n_drivers} and {a.n_evaders}; "
                         "give a plant of the same agents")


def run_open_loop(problem, plant: Plant, plan_solution, step: float) -> tuple[Trajectory, np.ndarray]:
    """The plan's controls applied unchanged to ``plant`` from the problem's true x0, step by step (the process noise is
    drawn once a step, as in the loop: the same draws): ``(trajectory, integrals of the stage cost per row)``."""
    run = plant.start(problem.x0, _quadrature(problem))
    times = np.asarray(plan_solution.times, float)
    kp, kc = np.asarray(plan_solution.kappa_p, float)[:-1], np.asarray(plan_solution.kappa_c, float)[:-1]
    plan = _Plan(times, np.asarray(plan_solution.states, float), kp, kc, np.zeros_like(kp), np.zeros_like(kp))
    t = 0.0
    while t < plan.end - 1e-12:
        b = min(t + step, plan.end)
        if plan.end - b < 1e-6 * step:
            b = plan.end
        run.advance(*plan.controls(t, b), max_row_spacing=step / ROWS_PER_STEP)
        t = b
    return run.trajectory(), run.integrals


def closed_loop_cost(problem, traj: Trajectory, integrals=None) -> dict:
    """The cost terms of a plant trajectory, as they enter J (module docstring)."""
    running_u = float(traj.running_cost())
    running = problem.running_weight * running_u
    if isinstance(problem, StabilizationProblem):
        q = np.asarray(integrals)[-1]
        terms = {"evaders": float(q[0]), "state": float(q[1]), "running": float(running)}
    else:
        t_end = traj.final_time
        terms = {"terminal": final_error(traj.layout.evader_positions(traj.final_state), problem.target), "running": float(running),
                 "time": float(problem.delta_time * t_end)}
    return {"total": float(sum(terms.values())), **terms}


def time_to_target(traj: Trajectory, target, tolerance: float) -> float | None:
    """The first time the evaders' barycenter is within ``tolerance`` of ``target``: :meth:`models.Trajectory.first_within`."""
    return traj.first_within(target, tolerance)


def _outcome(problem, traj: Trajectory, integrals) -> dict:
    """Closed-loop cost, time to target, herd radius, final miss of a plant trajectory."""
    evaders = traj.layout.evader_positions(traj.final_state)
    largest = miss(evaders, problem.target)
    return {"cost": closed_loop_cost(problem, traj, integrals), "final_time": traj.final_time, "running_unweighted": float(traj.running_cost()),
            "miss": largest, "final_error": final_error(evaders, problem.target), "reached": bool(largest <= problem.reach_tolerance),
            "time_to_target": time_to_target(traj, problem.target, problem.reach_tolerance),
            "max_herd_radius": float(np.max(traj.herd_radius())), "max_abs_kappa_c": float(np.max(np.abs(traj.kappa_c)))}


def _stats(values) -> dict:
    values = list(values)
    if not values:
        return {"median": None, "max": None, "mean": None}
    return {"median": float(statistics.median(values)), "max": float(max(values)), "mean": float(statistics.fmean(values))}


def summarise(problem, result: MPCResult, options: MPCOptions, plant: Plant, build_seconds: float, initial_seconds: float) -> dict:
    """The loop's summary: its outcome on the plant, the step solves' times, the failed steps and what was applied."""
    steps = result.steps
    failed = [{"step": s["step"], "time": s["time"], "status": s["status"], "applied": s["applied"]} for s in steps if not s["accepted"]]
    init = result.initial
    out = _outcome(problem, result.trajectory, result.integrals)
    out.update({
        "mpc": options.describe(),
        "plant": plant.describe(),
        "steps": len(steps) + 1,
        "step_solve_seconds": _stats(s["solve_seconds"] for s in steps),
        "step_seconds": _stats(s["solve_seconds"] + s["warm_seconds"] for s in steps),
        "step_iterations": _stats(s["iterations"] for s in steps),
        "failed_steps": len(failed),
        "failures": failed,
        "initial_solve": {"status": init.status, "iterations": init.iterations, "seconds": initial_seconds, "cost": dict(init.cost),
                          "final_time": init.final_time},
        "open_loop_plan_cost": float(init.cost["total"]),
        "build_seconds": build_seconds,
        "method": init.method.describe(),
    })
    return out


# --------------------------------------------------------------------------- the real-time benchmark


def bench_mpc(problem, plant=None, options=None, method=None, warm_start=None, solver=None) -> dict:
    """One loop (no open-loop run), timed: what ``gbr bench``'s ``mpc`` rows hold (its targets: problems.app.benchmark).

    Returns ``steps``, ``median_s`` and ``max_s`` (the step solves' IPOPT times), ``median_step_s`` (warm start + solve),
    ``iterations_median``, ``failed_steps``, ``intervals`` and ``horizon`` of the loop's NLP, ``cost`` (closed loop) and
    ``open_loop_cost`` (the first plan's), ``status``, and ``seconds`` {``build``, ``warm_start`` (the first plan),
    ``solve`` (the loop)}.
    """
    t0 = time.perf_counter()
    r = run_mpc(problem, plant, options, method, warm_start, solver, open_loop=False)
    s = r.summary
    first = s["initial_solve"]["seconds"]
    return {"status": "Solve_Succeeded" if s["failed_steps"] == 0 else f"{s['failed_steps']} failed steps", "steps": s["steps"],
            "median_s": s["step_solve_seconds"]["median"], "max_s": s["step_solve_seconds"]["max"], "median_step_s": s["step_seconds"]["median"],
            "iterations_median": s["step_iterations"]["median"], "iterations": int(s["step_iterations"]["max"] or 0), "failed_steps": s["failed_steps"],
            "intervals": s["method"]["intervals"], "horizon": s["mpc"]["horizon"], "cost": s["cost"]["total"], "open_loop_cost": s["open_loop_plan_cost"],
            "seconds": {"build": s["build_seconds"], "warm_start": first, "solve": time.perf_counter() - t0 - first - s["build_seconds"]}}

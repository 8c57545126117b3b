"""Receding-horizon control (MPC): the loop closed around a plant that may differ from the model.

:func:`run_mpc` steps a :class:`ocp.mpc.controller.Controller` (its docstring says how each step is
solved) on a :class:`models.Plant`: every ``step`` (Δt) it measures the plant, asks the controller for
the controls until the next step, and applies them; then the clock moves on by Δt.  Users with a plant
of their own step the controller themselves.

The summary's costs are those of the plant's trajectory, priced by the problem's own terms
(:func:`ocp.costs.price`): the running terms as CVODES quadratures along the run, the terminal ones at
its end -- guidance ``terminal`` (1/N) Σ|u_ei(t_end) − u_f|², ``running``, ``time`` = δ2 t_end;
stabilisation ``evaders``, ``state``, ``running`` integrated over the run.

An :class:`MPCResult` carries the verdicts of :mod:`ocp.outcome` for the loop: ``accepted`` (the first plan
and every step's solve accepted: no fallback), ``converged`` (all of them at Solve_Succeeded) and
``verified`` (the first plan's own verification).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field, replace

import numpy as np

from models import Plant, SimulationError, Trajectory, final_error, miss

from .. import outcome
from ..constraints import largest_values
from ..costs import price_run, pricing
from ..entry import solve
from .controller import Controller, Plan
from .options import MPCError, MPCOptions, ROWS_PER_STEP

__all__ = ["MPCResult", "run_mpc", "run_open_loop", "closed_loop_cost", "time_to_target", "bench_mpc", "summarise"]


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

    @property
    def accepted(self) -> bool:
        """The first plan and every step's solve were accepted (no step fell back to a shifted plan)."""
        return bool(self.initial.accepted and all(s["accepted"] for s in self.steps))

    @property
    def converged(self) -> bool:
        """The first plan and every step's solve ended at Solve_Succeeded."""
        return bool(self.initial.converged and all(outcome.converged(s["status"]) for s in self.steps))

    @property
    def verified(self) -> bool:
        """The first plan's controls reproduce its states (its own verification: the plant's run is a simulation already)."""
        return bool(self.initial.verified)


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
    ctl = Controller(problem, method, solver, options, warm_start, progress)
    options = ctl.options
    plant = plant or Plant(problem.model)
    _check_plant(problem, plant)
    run = plant.start(problem.x0, pricing(problem).integrand)
    t = 0.0
    while not ctl.finished:
        controls = ctl.step(run.measure(), t)
        if controls is None:
            break
        try:
            run.advance(controls.times, controls.kappa_p, controls.kappa_c, max_row_spacing=options.step / ROWS_PER_STEP)
        except SimulationError as exc:
            raise MPCError(f"the plant's simulation failed at step {len(ctl.steps)} (t = {t:.4g}): {exc}") from None
        t = float(controls.times[-1])
    traj = run.trajectory()
    result = MPCResult(traj, ctl.steps, ctl.initial, integrals=run.integrals)
    result.summary = summarise(problem, result, options, plant, ctl.build_seconds, ctl.initial_seconds)
    if open_loop:
        # The open-loop plan of the whole problem (receding: solved apart, over the full horizon), applied unchanged to the plant.
        full = replace(problem, x0=ctl.planned.x0)
        reference = ctl.initial if options.horizon != "receding" else solve(full, ctl.method, ctl.warm_start, ctl.solver)
        result.open_loop, integrals = run_open_loop(problem, plant, reference, options.step)
        result.summary["open_loop"] = _outcome(problem, result.open_loop, integrals) | {
            "plan_status": reference.status, "plan_cost": float(reference.cost["total"])}
    return result


def _check_plant(problem, plant: Plant) -> None:
    a, b = problem.model, plant.model
    if (a.n_drivers, a.n_evaders) != (b.n_drivers, b.n_evaders):
        raise ValueError(f"the plant has {b.n_drivers} drivers and {b.n_evaders} evaders, the problem {a.n_drivers} and {a.n_evaders}; "
                         "give a plant of the same agents")


def run_open_loop(problem, plant: Plant, plan_solution, step: float) -> tuple[Trajectory, np.ndarray]:
    """The plan's controls applied unchanged to ``plant`` from the problem's true x0, step by step (the process noise is
    drawn once a step, as in the loop: the same draws): ``(trajectory, integrals of the stage cost per row)``."""
    run = plant.start(problem.x0, pricing(problem).integrand)
    times = np.asarray(plan_solution.times, float)
    kp, kc = np.asarray(plan_solution.kappa_p, float)[:-1], np.asarray(plan_solution.kappa_c, float)[:-1]
    plan = Plan(times, np.asarray(plan_solution.states, float), kp, kc, np.zeros_like(kp), np.zeros_like(kp))
    t = 0.0
    while t < plan.end - 1e-12:
        b = min(t + step, plan.end)
        if plan.end - b < 1e-6 * step:
            b = plan.end
        run.advance(*plan.controls(t, b), max_row_spacing=step / ROWS_PER_STEP)
        t = b
    return run.trajectory(), run.integrals


def closed_loop_cost(problem, traj: Trajectory, integrals) -> dict:
    """The cost terms of a plant trajectory, as they enter J (module docstring): :func:`ocp.costs.price_run` of its integrals."""
    return price_run(problem, traj, integrals)


def time_to_target(traj: Trajectory, target, tolerance: float) -> float | None:
    """The first time the evaders' barycenter is within ``tolerance`` of ``target``: :meth:`models.Trajectory.first_within`."""
    return traj.first_within(target, tolerance)


def _outcome(problem, traj: Trajectory, integrals) -> dict:
    """Closed-loop cost, time to target, herd radius, final miss of a plant trajectory."""
    evaders = traj.layout.evader_positions(traj.final_state)
    largest = miss(evaders, problem.target)
    out = {"cost": closed_loop_cost(problem, traj, integrals), "final_time": traj.final_time, "running_unweighted": float(traj.running_cost()),
           "miss": largest, "final_error": final_error(evaders, problem.target), "reached": bool(largest <= problem.reach_tolerance),
           "time_to_target": time_to_target(traj, problem.target, problem.reach_tolerance),
           "max_herd_radius": float(np.max(traj.herd_radius())), "max_abs_kappa_c": float(np.max(np.abs(traj.kappa_c)))}
    if problem.hard_constraints:  # the world on the plant: each constraint's largest value along the run (positive: violated)
        out["constraints"] = largest_values(problem, traj)
    return out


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

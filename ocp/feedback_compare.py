"""The feedback law of Section 5 against the optimal control, on the same guidance problem.

The feedback (feedback1, optionally with the release feedback2) is run from
the problem's initial state until its arrival, the first pass of the evaders' barycenter
within the problem's reach tolerance of the target (:func:`models.feedback.run_to_arrival`), and its
cost is the problem's own pricing of that run (:func:`ocp.costs.price_run`: the same terms every solve
prices), for guidance::

    J = (1/N) sum_i |u_ei(t*) - u_f|^2 + (delta_running / M) sum_j int_0^t* kappa_c_j^2 dt + delta_time t*

(``sum_j`` without the ``1/M`` for ``driver_terms = "sum"``: ``problem.running_weight``.)

The optimal control is :func:`ocp.solve` warm-started from the same feedback
run (``FeedbackWarmStart``) with its final time set to ``t*``.  Without that
final time, ``FeedbackWarmStart`` takes the closest approach over the whole
t_f bounds, which for long bounds is a later pass after more turns (for
Figure 16a with bounds (0.5, 30): t = 25.88 instead of 7.25), so the
comparison passes ``final_time`` explicitly; the default choice is reported
beside it.
"""

from __future__ import annotations

import numpy as np

from models import FeedbackSchedule, simulate
from models.feedback import HerdingFeedback, feedback_report, run_to_arrival

from .costs import price_run, pricing

from .problem import GuidanceProblem
from .entry import solve
from .warmstart import FeedbackWarmStart

__all__ = ["feedback_run", "compare_feedback_optimal"]


def feedback_run(problem, law, cap: float, samples: int = 1001):
    """The law run on ``problem``'s set-up until its arrival (or ``cap``), with the problem's cost integrand as its
    quadrature: ``(trajectory ending there, closest approach)`` (:func:`models.feedback.run_to_arrival`)."""
    return run_to_arrival(problem.model, problem.x0, FeedbackSchedule(law), cap, problem.target, problem.reach_tolerance, samples,
                          quadrature=pricing(problem).integrand)


def _run_to(problem, law, final_time: float):
    """The law run to a fixed ``final_time`` with the problem's cost integrand as its quadrature (a fixed horizon is judged at t_f)."""
    return simulate(problem.model, problem.x0, FeedbackSchedule(law), final_time, samples=int(100 * final_time) + 1,
                    quadrature=pricing(problem).integrand)


def compare_feedback_optimal(problem, method=None, gain: float = 3.0, release=None, solver=None, samples_per_time: int = 100) -> dict:
    """Feedback1 (run to its closest approach) against the optimal control of ``problem``.

    Parameters
    ----------
    problem : GuidanceProblem
    method : transcription for :func:`ocp.solve` (its default when None)
    gain : float, kappa_bar_c of feedback1
    release : (upper, lower) or None, the release thresholds of feedback2
    solver : SolverOptions or None
    samples_per_time : int, output rows per time unit of the feedback run

    Returns
    -------
    dict
        ``feedback`` and ``optimal``, each with ``cost`` {total, terminal,
        running, time}, ``final_time`` (time to reach), ``running_unweighted``
        ((1/M) sum_j int kappa_c_j^2 dt), ``max_abs_kappa_c``, ``miss``
        (largest evader distance to the target at the final time); the
        feedback adds its ``report``, the optimal control ``success``,
        ``status``, ``iterations``, ``seconds``, ``verification``,
        ``warnings``; ``warm_start`` gives the final time used and the one
        ``FeedbackWarmStart`` would pick on its own; ``difference`` is optimal
        minus feedback.
    """
    if not isinstance(problem, GuidanceProblem):
        raise TypeError("compare_feedback_optimal needs a GuidanceProblem: the feedback law steers to a target, it does not stabilise")
    model, target = problem.model, np.asarray(problem.target, float)
    law = HerdingFeedback(tuple(target), gain=gain, release=release, kappa_p=problem.controls.pursuit[1])
    horizon = problem.horizon
    t_run = horizon.bounds[1] if horizon.free else horizon.final_time
    traj = simulate(model, problem.x0, FeedbackSchedule(law), t_run, samples=int(samples_per_time * t_run) + 1)
    report = feedback_report(traj, target, reach_tolerance=problem.reach_tolerance)
    # The run priced where it is judged: at its arrival (a free t_f), or at the fixed t_f.
    judged = feedback_run(problem, law, t_run, int(samples_per_time * t_run) + 1)[0] if horizon.free else _run_to(problem, law, t_run)
    notes = []
    if not horizon.free:
        # A fixed horizon: the feedback is judged where the problem is, at t_f.
        report = {**report, "t_closest": float(t_run), "running": float(traj.running_cost()), "evaders_at_closest": traj.evader_positions()[-1].tolist()}
    elif report["t_closest"] < horizon.bounds[0]:
        notes.append(f"the feedback's closest approach t = {report['t_closest']:.4g} is below the t_f bounds; the warm start uses the lower bound")
    t_star = float(report["t_closest"])
    feedback_terms = price_run(problem, judged)
    evaders = np.asarray(report["evaders_at_closest"], float)
    upto = traj.times <= t_star + 1e-12
    feedback = {
        "cost": feedback_terms,
        "final_time": t_star,
        "running_unweighted": float(report["running"]),
        "max_abs_kappa_c": float(np.max(np.abs(traj.kappa_c[upto]))),
        "miss": float(np.max(np.linalg.norm(evaders - target, axis=1))),
        "reached": bool(np.max(np.linalg.norm(evaders - target, axis=1)) <= problem.reach_tolerance),
        "report": dict(report),
    }

    default_tf = None
    if horizon.free:
        default_tf, _ = FeedbackWarmStart(gain=gain, release=release).initial(problem)
    t_ws = min(max(t_star, horizon.bounds[0]), horizon.bounds[1]) if horizon.free else None
    warm = FeedbackWarmStart(gain=gain, release=release, final_time=t_ws)
    sol = solve(problem, method, warm_start=warm, solver=solver)
    optimal = {
        "cost": dict(sol.cost),
        "final_time": float(sol.final_time),
        "running_unweighted": float(sol.running_unweighted),
        "max_abs_kappa_c": sol.max_abs("kappa_c"),
        "miss": sol.miss,
        "reached": sol.reached,
        "success": sol.success,
        "status": sol.status,
        "iterations": sol.iterations,
        "seconds": dict(sol.seconds),
        "verification": dict(sol.verification),
        "warnings": list(sol.warnings),
        "method": sol.method.describe(),
    }
    keys = ("final_time", "running_unweighted", "max_abs_kappa_c", "miss")
    difference = {k: optimal[k] - feedback[k] for k in keys}
    difference["cost_total"] = optimal["cost"]["total"] - feedback["cost"]["total"]
    return {
        "problem": problem.name,
        "gain": float(gain),
        "release": None if release is None else list(release),
        "feedback": feedback,
        "optimal": optimal,
        "difference": difference,
        "warm_start": {"final_time": t_ws if horizon.free else horizon.final_time, "feedback_warm_start_default_final_time": default_tf},
        "notes": notes,
    }

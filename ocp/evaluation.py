"""A solution judged by what its controls do: a converged re-simulation of its controls from x0.

The transcription's numbers (``Solution.cost``, ``final_error``, ``miss``) are those of its own states.
:func:`resimulated` integrates the piecewise-constant controls from x0 by CVODES -- one run per control
interval, restarted only where the controls switch -- with the problem's cost integrand as quadratures
(:mod:`ocp.costs`: the same terms every transcription prices), and prices that run: the running terms
are its quadratures, the terminal ones (the guidance miss, the waypoint misses) its states at t_f and
at the phase ends.

:func:`converged_resimulation` runs it at two tolerances (:data:`TOLERANCES`) and says whether they
agree (:data:`AGREEMENT`); where they do not, a third run at :data:`TIGHTER` decides (the reported numbers
are converged when they do not move as the tolerance is tightened): on an unstable optimum (Figure 12's drivers pin the evader from both sides)
the re-simulation amplifies whatever error the integrator makes, and a number that moves with the
integrator's tolerance is not a property of the controls.
"""

from __future__ import annotations

import numpy as np

from models import PiecewiseSchedule, Trajectory, final_error, miss, simulate

from .costs import price, pricing

__all__ = ["resimulated", "converged_resimulation", "price_controls", "TOLERANCES", "TIGHTER", "AGREEMENT"]

# CVODES's tolerances (rtol = atol) of the two re-simulations: the reported one first, the check second; where
# those disagree, the reported one is checked against a tighter run (a long unstable herd run at 1e-10 can be
# the one that has not converged).
TOLERANCES = (1e-12, 1e-10)
TIGHTER = 1e-13
# Two re-simulations agree when each number (the gap, J, the final error, the miss) differs by at most
# this fraction of itself plus this absolute floor.
AGREEMENT = (0.01, 1e-7)


def resimulated(sol, rtol: float = TOLERANCES[0], atol: float | None = None):
    """``(trajectory at the nodes, numbers)``: the re-simulation of ``sol``'s controls and what it gives.

    ``numbers``: ``cost`` (the terms as they enter J, and ``total``), ``running_unweighted``, ``final_error``, ``miss``,
    ``reached`` -- the same keys as the solution's own, read from the re-simulation.
    Raises :class:`models.SimulationError` when the re-simulation breaks down.
    """
    problem = sol.problem
    atol = rtol if atol is None else atol
    traj = simulate(sol.model, problem.x0, sol.schedule(), sol.final_time, times=sol.times, rtol=rtol, atol=atol,
                    quadrature=pricing(problem).integrand)
    rows = np.searchsorted(traj.times, np.asarray(sol.times, float) - 1e-12 * max(1.0, sol.final_time))
    at_nodes = Trajectory(traj.times[rows], traj.states[rows], traj.kappa_p[rows], traj.kappa_c[rows], traj.model)
    ends = sol.phase_ends
    phase_states = None if ends is None else at_nodes.states[ends]
    cost = price(problem, traj.integrals[-1], at_nodes.states[-1], sol.final_time, phase_states, sol.durations)
    running_unweighted = cost.pop("running_unweighted")
    evaders = sol.layout.evader_positions(at_nodes.states[-1])
    if ends is not None:  # waypoints: the barycenter's largest distance to its waypoint at the phase ends
        largest = float(np.max(np.linalg.norm(at_nodes.barycenter()[ends] - problem.waypoints, axis=1)))
    else:
        largest = miss(evaders, problem.target)
    numbers = {"cost": cost, "running_unweighted": float(running_unweighted), "final_error": final_error(evaders, problem.target),
               "miss": largest, "reached": bool(largest <= problem.reach_tolerance)}
    return at_nodes, numbers


def _agree(a: float, b: float) -> bool:
    fraction, floor = AGREEMENT
    return bool(abs(a - b) <= fraction * abs(a) + floor)


def converged_resimulation(sol) -> dict:
    """The re-simulation at :data:`TOLERANCES`: ``trajectory`` and ``numbers`` of the first (the reported one), its
    ``gap`` (the largest position gap to the solution's states at the nodes), and ``convergence``: each tolerance's
    gap and numbers, and ``converged`` -- whether the two agree on all of them (:data:`AGREEMENT`).
    Raises :class:`models.SimulationError` when a re-simulation breaks down."""
    L = sol.layout

    def run(tol):
        traj, numbers = resimulated(sol, tol)
        return tol, traj, numbers, L.position_gap(sol.states, traj.states)

    def values(entry):
        n = entry[2]
        return {"gap": entry[3], "total": n["cost"]["total"], "final_error": n["final_error"], "miss": n["miss"]}

    def agrees(check) -> bool:
        return all(_agree(first[k], values(check)[k]) for k in ("gap", "total", "final_error", "miss"))

    runs = [run(tol) for tol in TOLERANCES]
    (_, traj, numbers, gap) = runs[0]
    first = values(runs[0])
    converged = agrees(runs[1])
    if not converged:  # the check disagrees: is it the reported run or the looser one that has not converged?
        runs.append(run(TIGHTER))
        converged = agrees(runs[-1])
    convergence = {"tolerances": [r[0] for r in runs], "runs": [values(r) for r in runs], "converged": converged,
                   "rule": f"each of gap, J, final error and miss of the run at {TOLERANCES[0]:g} agrees within {AGREEMENT[0]:.0%} of itself "
                           f"plus {AGREEMENT[1]:g} with the run at {TOLERANCES[1]:g}, or else with one at {TIGHTER:g}"}
    return {"trajectory": traj, "numbers": numbers, "gap": gap, "convergence": convergence}


def price_controls(problem, times, kappa_p, kappa_c, rtol: float = TOLERANCES[0]) -> dict:
    """J's terms of ``problem`` (guidance or stabilisation) for piecewise-constant controls re-simulated from its x0:
    ``{"total": J, name: value, ..., "running_unweighted": ...}``.  Rows k of ``kappa_p``, ``kappa_c`` (K + 1, M) act on
    ``[times[k], times[k + 1])`` (a solution's own rows): the one pricing, for a trajectory judged by another cost."""
    times = np.asarray(times, float)
    schedule = PiecewiseSchedule(times, np.asarray(kappa_p, float)[:-1].T, np.asarray(kappa_c, float)[:-1].T)
    traj = simulate(problem.model, problem.x0, schedule, float(times[-1]), times=times, rtol=rtol, atol=rtol,
                    quadrature=pricing(problem).integrand)
    return price(problem, traj.integrals[-1], traj.states[-1], float(times[-1]))

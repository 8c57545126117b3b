"""A solution judged by what its controls do: the cost terms and final error of a re-simulation.

The transcription's numbers (``Solution.cost``, ``final_error``, ``miss``) are those of its own
states.  :func:`resimulated` re-simulates the piecewise-constant controls from x0 by CVODES
(:meth:`ocp.solution.Solution.sample`) and evaluates the same terms on that trajectory: the
running and time terms depend on the controls and t_f only and are the same; the state terms
(the stabilisation integrals, the guidance terminal miss, the waypoint misses) are the
re-simulation's.  The stabilisation integrals are composite Simpson sums with ``SUBPANELS``
panels per control interval, on which the state is smooth (its control is constant there).
"""

from __future__ import annotations

import numpy as np

from models import Trajectory, final_error, miss

from .costs import stage_cost_function
from .problem import StabilizationProblem

__all__ = ["resimulated", "simpson_grid", "SUBPANELS"]

# Simpson panels per control interval (even): the quadrature error is then far below the verification tolerance.
SUBPANELS = 8


def simpson_grid(times, panels: int = SUBPANELS):
    """``(grid, node_rows, weights)``: ``panels`` equal panels in every interval of ``times``; the
    rows of ``grid`` that are the nodes; Simpson weights that integrate a function sampled on ``grid``."""
    t = np.asarray(times, float)
    h = np.diff(t)
    s = np.linspace(0.0, 1.0, panels + 1)
    grid = np.concatenate([t[:1], (t[:-1, None] + h[:, None] * s[None, 1:]).ravel()])
    simpson = np.ones(panels + 1)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    weights = np.zeros(grid.size)
    for k in range(h.size):  # interval k covers rows k*panels ... (k+1)*panels
        weights[k * panels:(k + 1) * panels + 1] += simpson * h[k] / (3.0 * panels)
    return grid, np.arange(t.size) * panels, weights


def resimulated(sol):
    """``(trajectory at the nodes, numbers)``: the re-simulation of ``sol``'s controls and what it gives.

    ``numbers``: ``cost`` (the terms as they enter J, and ``total``), ``final_error``, ``miss``,
    ``reached`` -- the same keys as the solution's own, read from the re-simulated states.
    Raises :class:`models.SimulationError` when the re-simulation breaks down.
    """
    problem = sol.problem
    stabilization = isinstance(problem, StabilizationProblem)
    grid, nodes, weights = simpson_grid(sol.times, SUBPANELS if stabilization else 1)
    fine = sol.sample(grid)
    at_nodes = _rows(fine, nodes)
    L = sol.layout
    evaders = L.evader_positions(at_nodes.states[-1])
    cost = {k: float(v) for k, v in sol.cost.items() if k != "total"}
    if stabilization:
        integrand = stage_cost_function(problem).map(grid.size)(fine.states.T)
        q = np.asarray(integrand, float) @ weights
        cost["evaders"], cost["state"] = float(q[0]), float(q[1])
        largest = miss(evaders, problem.target)
    elif sol.phase_ends is not None:  # waypoints: the evaders' mean square distance to each phase's waypoint, weighted
        ends = L.evader_positions(at_nodes.states[sol.phase_ends])
        cost["waypoints"] = float(problem.waypoint_weight * sum(final_error(e, w) for e, w in zip(ends, problem.waypoints)))
        largest = float(np.max(np.linalg.norm(ends.mean(axis=1) - problem.waypoints, axis=1)))
    else:
        cost["terminal"] = final_error(evaders, problem.target)
        largest = miss(evaders, problem.target)
    cost["total"] = float(sum(cost.values()))
    numbers = {"cost": cost, "final_error": final_error(evaders, problem.target), "miss": largest,
               "reached": bool(largest <= problem.reach_tolerance)}
    return at_nodes, numbers


def _rows(traj, rows):
    """The trajectory restricted to ``rows`` (a re-simulation's node rows)."""
    return Trajectory(traj.times[rows], traj.states[rows], traj.kappa_p[rows], traj.kappa_c[rows], traj.model)

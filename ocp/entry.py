"""``solve(problem, method, warm_start, solver)``: the one entry point of the OCP core (``ocp.solve``).

It fills in what is not given by :func:`recommended` (the settings that were fastest
among those that converged reliably, results/tuning.md), adds the IPOPT options of the
problem's kind (:func:`ocp.tuning.problem_defaults`) and runs :func:`ocp.engine.solve_problem`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from . import blas
from .barycenter import BarycenterWarmStart
from .engine import solve_problem
from .methods import WAYPOINTS_METHOD, DirectCollocation, SingleShooting
from .options import SolverOptions, check_ipopt_options
from .problem import GuidanceProblem, StabilizationProblem, WaypointsProblem
from .reduced import solve_single_shooting
from .resources import check_resources
from .solution import Solution
from .tuning import problem_defaults
from .warmstart import ConstantWarmStart, SolutionWarmStart
from .waypoints import WaypointWarmStart

__all__ = ["solve", "dispatch", "recommended", "default_warm_start", "SINGLE_SHOOTING_FROM"]

# The herd size from which a stabilisation or a guidance problem is solved in the reduced space by default: there it
# was faster, and verified where collocation was not (docs/large-herds.md has the side-by-side measurements).
SINGLE_SHOOTING_FROM = 16


def reduced_by_default(problem) -> bool:
    """Whether :func:`solve` without a method takes the reduced space: a herd of :data:`SINGLE_SHOOTING_FROM` or more, in a
    stabilisation or a guidance problem with no terms of its own (the reduced space keeps only the controls' bounds)."""
    return (isinstance(problem, (StabilizationProblem, GuidanceProblem)) and problem.model.n_evaders >= SINGLE_SHOOTING_FROM
            and not problem.terms and problem.model.driver_repulsion == "mean")


def recommended(problem):
    """``(method, SolverOptions, warm_start)`` for this kind and size of problem.

    * Guidance: Radau collocation (K = 100, d = 3, second-order form), the constant-control fit.
    * Waypoints: multiple shooting, 30 intervals per waypoint, from the off-bang-off chain
      (:class:`ocp.waypoints.WaypointWarmStart`).
    * Stabilisation: the same transcription; the constant warm start kappa_c = 0 over the
      whole horizon for one evader (the fit reaches a worse local solution of Figure 13),
      for a herd the barycenter warm start (:class:`ocp.barycenter.BarycenterWarmStart`).

    :func:`solve` without a method takes the reduced space (:class:`ocp.SingleShooting`, same K)
    instead for a stabilisation of :data:`SINGLE_SHOOTING_FROM` evaders or more, where it is faster
    (docs/large-herds.md); this function keeps returning a transcription, which the MPC loop (:mod:`ocp.mpc`) needs.
    """
    if isinstance(problem, WaypointsProblem):
        return WAYPOINTS_METHOD, SolverOptions(), WaypointWarmStart()
    if not isinstance(problem, StabilizationProblem):
        return DirectCollocation(), SolverOptions(), ConstantWarmStart()
    if problem.model.n_evaders == 1:
        warm = ConstantWarmStart(0.0, problem.final_time)
    else:
        warm = BarycenterWarmStart()
    return DirectCollocation(), SolverOptions(), warm


def default_warm_start(problem):
    """The warm start :func:`recommended` picks for ``problem``."""
    return recommended(problem)[2]


def solve(problem, method=None, warm_start=None, solver: SolverOptions | None = None, continuation=None, progress=None) -> Solution:
    """Transcribe ``problem`` with ``method``, solve it with IPOPT from ``warm_start``, and verify the result.

    Parameters
    ----------
    problem : GuidanceProblem or StabilizationProblem
    method : MultipleShooting, DirectCollocation or SingleShooting (default: :func:`recommended`; for a
        stabilisation of :data:`SINGLE_SHOOTING_FROM` evaders or more, SingleShooting)
    warm_start : a warm start of :mod:`ocp.warmstart` or :mod:`ocp.barycenter` (default: :func:`recommended`)
    solver : SolverOptions (default: :func:`recommended`)
    continuation : None, int or sequence of int
        Grid continuation: solve first on coarser grids and warm-start each
        finer one from the last solution.  An int ``c`` solves on ``K // c``
        first; a sequence gives the coarse K's, coarsest first.  The coarse
        solves' seconds are added to ``seconds["continuation"]``.
    progress : callable ``progress(event, **info)``, optional
        Told of each phase (``"phase"``: build, warm start, solve, verification) and each IPOPT
        iteration (``"iteration"``: iteration, objective, infeasibility, elapsed).

    Returns
    -------
    Solution
        Always returned, converged or not: ``solution.success`` and
        ``solution.status`` say which.  The last iterate is kept on failure.
    """
    if method is None or solver is None or warm_start is None:
        rec = recommended(problem)
        if method is None and reduced_by_default(problem):
            rec = (SingleShooting(int(rec[0].intervals)), *rec[1:])
        method, solver, warm_start = method or rec[0], solver or rec[1], warm_start or rec[2]
    if method.name == SingleShooting.name:
        method.check(problem, solver)  # a problem it cannot solve fails now
    check_ipopt_options(solver.options)  # a bad option fails now, not after the build
    check_resources(problem, method, solver.memory_limit_gb, warm_start=warm_start)  # nor a problem (or its warm start) too large for the machine
    with blas.solve_threads():  # the warm starts' small IPOPT fits too: one thread, and the same rounding, throughout
        return _solve(problem, method, warm_start, solver, continuation, progress)


def dispatch(problem, method, warm_start, solver: SolverOptions, seconds: dict | None = None, progress=None) -> Solution:
    """One solve by ``method``'s own route, all settings given: the reduced space for :class:`SingleShooting`, else a
    transcription (:func:`ocp.engine.solve_problem`) with the IPOPT options of the problem's kind."""
    if method.name == SingleShooting.name:
        return solve_single_shooting(problem, method, warm_start, solver, seconds, progress)
    return solve_problem(problem, method, warm_start, solver, problem_defaults(problem), seconds, progress)


def _solve(problem, method, warm_start, solver, continuation, progress) -> Solution:
    seconds = {}
    coarse = _continuation_grids(method, continuation)
    if not coarse:  # with a continuation, the coarsest solve binds the warm start to its own grid
        warm_start = warm_start.for_solve(method, solver, progress)  # a warm start that solves (multi-start) solves as this solve does
    else:
        t0 = time.perf_counter()
        steps = []
        for K in coarse:
            sol = solve(problem, method.with_intervals(K), warm_start, solver)
            steps.append({"intervals": K, "status": sol.status, "iterations": sol.iterations, "seconds": sum(sol.seconds.values())})
            warm_start = _ContinuationWarmStart(sol, tuple(steps))
        solver = _refining(solver)
        seconds["continuation"] = time.perf_counter() - t0
    return dispatch(problem, method, warm_start, solver, seconds, progress)


def _continuation_grids(method, continuation) -> list[int]:
    if continuation is None or continuation is False:
        return []
    K = int(method.intervals)
    if isinstance(continuation, (int, np.integer)) and not isinstance(continuation, bool):
        if continuation < 2:
            return []
        grids = [max(1, K // int(continuation))]
    else:
        grids = [int(k) for k in continuation]
    if any(k < 1 or k >= K for k in grids) or grids != sorted(grids):
        raise ValueError(f"continuation grids {grids} must increase and lie below K = {K}")
    return grids


@dataclass(frozen=True)
class _ContinuationWarmStart(SolutionWarmStart):
    """A coarse solution as the warm start of the next grid (describes the whole chain)."""

    steps: tuple = ()
    kind = "continuation"

    def describe(self):
        return {"kind": self.kind, "from": list(self.steps)}


def _refining(solver: SolverOptions) -> SolverOptions:
    """Options for a solve that starts near its solution: a small initial barrier (unless given)."""
    if "mu_init" in solver.options or "ipopt.mu_init" in solver.options:
        return solver
    return replace(solver, options={**solver.options, "mu_init": 1e-4})

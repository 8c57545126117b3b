"""``solve(problem, method, warm_start, solver)``: the one entry point of the OCP core."""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from models import SimulationError

from .methods import DirectCollocation
from .problem import GuidanceProblem
from .solution import ACCEPTABLE_STATUS, Solution
from .warmstart import ConstantWarmStart, interval_averages

__all__ = ["SolverOptions", "solve", "default_warm_start"]


@dataclass(frozen=True)
class SolverOptions:
    """IPOPT settings.

    Parameters
    ----------
    max_iter : int
    tol : float
    options : dict
        Passed to IPOPT as they are (``{"mu_strategy": "adaptive"}``, ...); keys
        without a prefix get ``ipopt.``.
    verbose : bool
        Print IPOPT's iteration log.
    expand : bool
        Expand the NLP's MX graph to SX.  Off by default: the per-interval
        functions are already SX, and expanding the mapped graph costs seconds
        of construction (4.3 s against 0.09 s for Figure 7 by multiple shooting)
        for a small gain per evaluation.
    """

    max_iter: int = 3000
    tol: float = 1e-8
    options: dict = field(default_factory=dict)
    verbose: bool = False
    expand: bool = False

    def __post_init__(self):
        if int(self.max_iter) < 0:
            raise ValueError(f"max_iter = {self.max_iter} must be >= 0")
        if not (np.isfinite(self.tol) and self.tol > 0):
            raise ValueError(f"tol = {self.tol} must be > 0")

    def nlpsol_options(self, n_states: int) -> dict:
        opts = {
            "ipopt.max_iter": int(self.max_iter),
            "ipopt.tol": float(self.tol),
            "ipopt.print_level": 5 if self.verbose else 0,
            "ipopt.sb": "yes",
            "print_time": bool(self.verbose),
            "expand": bool(self.expand),
        }
        for key, value in self.options.items():
            opts[key if "." in key else f"ipopt.{key}"] = value
        return opts


def default_warm_start(problem):
    """The constant-control fit (guidance); for stabilisation, the same fit capped at the fixed horizon."""
    return ConstantWarmStart()


def solve(problem, method=None, warm_start=None, solver: SolverOptions | None = None) -> Solution:
    """Transcribe ``problem`` with ``method``, solve it with IPOPT from ``warm_start``, and verify the result.

    Parameters
    ----------
    problem : GuidanceProblem or StabilizationProblem
    method : MultipleShooting or DirectCollocation (default: Radau collocation, K = 100, d = 3)
    warm_start : a warm start of :mod:`ocp.warmstart` (default: the constant-control fit)
    solver : SolverOptions

    Returns
    -------
    Solution
        Always returned, converged or not: ``solution.success`` and
        ``solution.status`` say which.  The last iterate is kept on failure.
    """
    method = method or DirectCollocation()
    warm_start = warm_start or default_warm_start(problem)
    solver = solver or SolverOptions()
    seconds = {}

    t0 = time.perf_counter()
    tr = method.transcribe(problem)
    nlp_solver = ca.nlpsol("gbr", "ipopt", tr.nlp, solver.nlpsol_options(problem.model.n_states))
    seconds["build"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    tf0, schedule = warm_start.initial(problem)
    K = int(method.intervals)
    kp0, kc0 = interval_averages(schedule, problem.model, problem.x0, tf0, K)
    w0 = _initial_vector(tr, warm_start, tf0, kp0, kc0)
    seconds["warm_start"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    result = nlp_solver(x0=w0, lbx=tr.variables.lower, ubx=tr.variables.upper, lbg=tr.lbg, ubg=tr.ubg)
    seconds["solve"] = time.perf_counter() - t0
    stats = nlp_solver.stats()
    status = str(stats.get("return_status", "unknown"))
    w = np.asarray(result["x"]).ravel()

    blocks = tr.variables.unpack(w)
    tf = float(blocks["t_f"][0, 0])
    times = np.linspace(0.0, tf, K + 1)
    kp = np.vstack([blocks["kappa_p"].T, blocks["kappa_p"][:, -1]])
    kc = np.vstack([blocks["kappa_c"].T, blocks["kappa_c"][:, -1]])
    terms = {k: float(v) for k, v in tr.cost_terms(w=w).items()}
    running_unweighted = terms.pop("running_unweighted")
    notes = []
    if status == ACCEPTABLE_STATUS:
        notes.append("IPOPT stopped at an acceptable level, not at the requested tolerance (Solved_To_Acceptable_Level)")
        warnings.warn(notes[-1], RuntimeWarning, stacklevel=2)

    sol = Solution(
        problem=problem,
        method=method,
        times=times,
        states=blocks["X"].T.copy(),
        kappa_p=kp,
        kappa_c=kc,
        final_time=tf,
        cost=terms,
        running_unweighted=running_unweighted,
        status=status,
        iterations=int(stats.get("iter_count", -1)),
        seconds=seconds,
        warnings=notes,
        warm_start=warm_start.describe() | {"final_time_used": float(tf0)},
        raw={"w": w, "lam_g": np.asarray(result["lam_g"]).ravel(), "lam_x": np.asarray(result["lam_x"]).ravel()},
    )
    t0 = time.perf_counter()
    sol.verification = verify(sol)
    seconds["verify"] = time.perf_counter() - t0
    if isinstance(problem, GuidanceProblem) and sol.active_bounds().get("final_time") in ("lower", "upper"):
        sol.warnings.append(f"t_f = {tf:.6g} is at its {sol.active_bounds()['final_time']} bound {problem.horizon.bounds}")
    return sol


def _initial_vector(tr, warm_start, tf0, kp0, kc0) -> np.ndarray:
    if warm_start.simulated:
        try:
            return tr.initial_guess(tf0, kp0, kc0)
        except SimulationError as exc:
            raise ValueError(f"the warm start cannot be simulated ({exc}); choose another warm_start") from None
    values = {name: np.zeros(b.symbol.shape) for name, b in tr.variables.blocks.items()}
    for name in ("X", "Z"):
        if name in values:
            values[name] = np.tile(tr.problem.x0[:, None], (1, values[name].shape[1]))
    values.update({"kappa_p": kp0, "kappa_c": kc0, "t_f": tf0})
    return tr.variables.pack(values)


def verify(sol: Solution) -> dict:
    """Re-simulate the optimal controls by CVODES; the largest gap of any agent's position at the nodes."""
    try:
        traj = sol.sample(sol.times)
    except SimulationError as exc:
        return {"max_position_error": float("inf"), "error": str(exc)}
    L = sol.layout
    own = np.concatenate([L.driver_positions(sol.states), L.evader_positions(sol.states)], axis=1)
    sim = np.concatenate([traj.driver_positions(), traj.evader_positions()], axis=1)
    gap = float(np.max(np.linalg.norm(own - sim, axis=-1)))
    final_gap = float(np.max(np.linalg.norm(own[-1] - sim[-1], axis=-1)))
    return {"max_position_error": gap, "final_position_error": final_gap, "integrator": "cvodes"}

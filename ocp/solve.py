"""``solve(problem, method, warm_start, solver)``: the one entry point of the OCP core."""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from models import SimulationError, simulate_intervals

from . import blas
from .performance import jit_available, nlp_derivatives, recommended
from .problem import GuidanceProblem
from .solution import ACCEPTABLE_STATUS, Solution
from .warmstart import SolutionWarmStart, interval_averages

__all__ = ["SolverOptions", "solve", "default_warm_start", "build_solver"]


@dataclass(frozen=True)
class SolverOptions:
    """IPOPT settings, and how the NLP's derivatives are evaluated.

    Parameters
    ----------
    max_iter : int
    tol : float
    options : dict
        Passed to IPOPT as they are (``{"mu_strategy": "adaptive"}``, ...); keys
        without a prefix get ``ipopt.``; keys with one (``"print_time"``,
        ``"ipopt.xyz"``) go to ``nlpsol`` as they are.  They override gbr's own
        defaults (``mumps_pivot_order`` by size, see :func:`mumps_ordering`; no MUMPS scaling, :data:`MUMPS_DEFAULTS`).
    verbose : bool
        Print IPOPT's iteration log.
    expand : bool
        Expand the NLP's MX graph to SX (only with ``derivatives="casadi"``).
        Off by default: the per-interval functions are already SX, and
        expanding the mapped graph costs seconds of construction (4.3 s against
        0.09 s for Figure 7 by multiple shooting) for a small gain per evaluation.
    hessian : {"exact", "limited-memory"}
        The exact Hessian of the Lagrangian, or IPOPT's L-BFGS approximation.
    derivatives : {"structured", "casadi"}
        "structured" (default): differentiate one interval symbolically and
        assemble the NLP's Jacobian and Hessian from the mapped copies
        (:func:`ocp.performance.nlp_derivatives`); "casadi": CasADi's AD on the
        whole NLP graph (the old behaviour, much slower for herds).
    parallel : int
        Threads for the per-interval derivative evaluations (structured only).
    jit : bool
        JIT-compile the per-interval derivative functions with the system C
        compiler (structured only; ignored, with a warning, without a compiler).
    """

    max_iter: int = 3000
    tol: float = 1e-8
    options: dict = field(default_factory=dict)
    verbose: bool = False
    expand: bool = False
    hessian: str = "exact"
    derivatives: str = "structured"
    parallel: int = 1
    jit: bool = False

    def __post_init__(self):
        if int(self.max_iter) < 0:
            raise ValueError(f"max_iter = {self.max_iter} must be >= 0")
        if not (np.isfinite(self.tol) and self.tol > 0):
            raise ValueError(f"tol = {self.tol} must be > 0")
        if self.hessian not in ("exact", "limited-memory"):
            raise ValueError(f"hessian = {self.hessian!r}: use 'exact' or 'limited-memory'")
        if self.derivatives not in ("structured", "casadi"):
            raise ValueError(f"derivatives = {self.derivatives!r}: use 'structured' or 'casadi'")
        if int(self.parallel) < 1:
            raise ValueError(f"parallel = {self.parallel} must be >= 1 (threads)")

    def describe(self) -> dict:
        return {"hessian": self.hessian, "derivatives": self.derivatives, "parallel": int(self.parallel), "jit": bool(self.jit),
                "max_iter": int(self.max_iter), "tol": float(self.tol), "options": dict(self.options)}

    def nlpsol_options(self, n_states: int) -> dict:
        opts = {
            "ipopt.max_iter": int(self.max_iter),
            "ipopt.tol": float(self.tol),
            "ipopt.print_level": 5 if self.verbose else 0,
            "ipopt.sb": "yes",
            "print_time": bool(self.verbose),
            "expand": bool(self.expand) and self.derivatives == "casadi",
        }
        if self.hessian == "limited-memory":
            opts["ipopt.hessian_approximation"] = "limited-memory"
        for key, value in self.options.items():
            opts[key if "." in key or key in _NLPSOL_KEYS else f"ipopt.{key}"] = value
        return opts


# Options of nlpsol itself (not IPOPT's) that may be given without a prefix.
_NLPSOL_KEYS = {"print_time", "expand", "record_time", "error_on_fail", "verbose_init", "bound_consistency", "calc_lam_x", "calc_lam_p"}


def default_warm_start(problem):
    """The default warm start (see :func:`ocp.performance.recommended`).

    Guidance: the constant-control fit.  Stabilisation: kappa_p = 1, kappa_c = 0
    over the whole horizon for one evader (the fit reaches a worse local
    solution of Figure 13, J = 27.59 against 23.29); for a herd, the optimal
    controls of the herd's barycenter (:class:`ocp.warmstart.BarycenterWarmStart`).
    """
    return recommended(problem)[2]


def solve(problem, method=None, warm_start=None, solver: SolverOptions | None = None, continuation=None) -> Solution:
    """Transcribe ``problem`` with ``method``, solve it with IPOPT from ``warm_start``, and verify the result.

    Parameters
    ----------
    problem : GuidanceProblem or StabilizationProblem
    method : MultipleShooting or DirectCollocation
        Default: :func:`ocp.performance.recommended` (guidance: Radau
        collocation, K = 100, d = 3; stabilisation: the same in second-order form).
    warm_start : a warm start of :mod:`ocp.warmstart` (default: :func:`default_warm_start`)
    solver : SolverOptions (default: :func:`ocp.performance.recommended`)
    continuation : None, int or sequence of int
        Grid continuation: solve first on coarser grids and warm-start each
        finer one from the last solution.  An int ``c`` solves on ``K // c``
        first; a sequence gives the coarse K's, coarsest first.  The coarse
        solves' seconds are added to ``seconds["continuation"]``.

    Returns
    -------
    Solution
        Always returned, converged or not: ``solution.success`` and
        ``solution.status`` say which.  The last iterate is kept on failure.
    """
    rec = None
    if method is None or solver is None or warm_start is None:
        rec = recommended(problem)
    method = method or rec[0]
    solver = solver or rec[1]
    warm_start = warm_start or rec[2]
    seconds = {}
    coarse = _continuation_grids(method, continuation)
    if coarse:
        t0 = time.perf_counter()
        steps = []
        for K in coarse:
            sol = solve(problem, method.with_intervals(K), warm_start, solver)
            steps.append({"intervals": K, "status": sol.status, "iterations": sol.iterations, "seconds": sum(sol.seconds.values())})
            warm_start = _ContinuationWarmStart(sol, tuple(steps))
        solver = _refining(solver)
        seconds["continuation"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    tr = method.transcribe(problem)
    nlp_solver = build_solver(tr, solver)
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
    timing = {k[len("t_wall_"):]: float(v) for k, v in stats.items() if k.startswith("t_wall_nlp_")}
    timing["ipopt_other"] = max(0.0, seconds["solve"] - sum(timing.values()))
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
        raw={"w": w, "lam_g": np.asarray(result["lam_g"]).ravel(), "lam_x": np.asarray(result["lam_x"]).ravel(), "timing": timing,
             "solver": solver.describe() | {"ipopt_defaults": dict(tr.ipopt_added), "blas": blas.status()["active"]}, "n_variables": int(w.size), "n_constraints": int(tr.lbg.size)},
    )
    t0 = time.perf_counter()
    sol.verification = verify(sol)
    seconds["verify"] = time.perf_counter() - t0
    local = sol.verification.get("max_interval_error", 0.0)
    if not local <= LOCAL_ERROR_WARNING:
        sol.warnings.append(f"the transcription's local error is {local:.2g} (> {LOCAL_ERROR_WARNING:g}): the solution is not a trajectory "
                            f"of the model between its nodes (a driver passing an evader faster than the grid resolves?); "
                            f"refine the grid (--intervals) and check verification")
    if isinstance(problem, GuidanceProblem) and sol.active_bounds().get("final_time") in ("lower", "upper"):
        sol.warnings.append(f"t_f = {tf:.6g} is at its {sol.active_bounds()['final_time']} bound {problem.horizon.bounds}")
    return sol


# Above this local re-simulation error (largest position gap at an interval's end) a solve
# says that its states are not a trajectory of the model.
LOCAL_ERROR_WARNING = 1e-3


# MUMPS's automatic ordering is far worse than METIS (nested dissection) on the
# banded, block-dense KKT systems of large transcriptions: 138 s against 1.6 s
# per iteration for Figure 14 by collocation (K = 100), 0.5 s against 0.1 s for
# Figure 13; on small ones (Figure 7, 3400 variables) METIS is slower (0.19 s
# against 0.46 s of solve, and two more iterations).
METIS_ABOVE = 6000


# MUMPS's scaling of the KKT matrix (MC64 permutation and row/column scaling) is
# recomputed at every factorisation and, on these transcriptions, makes IPOPT's
# steps worse rather than better.  Second-order Radau, K = 100, IPOPT iterations
# and seconds with scaling / without: Figure 8a 366 (Acceptable) / 127, 17.7 / 5.2 s;
# 8b 39 / 36; 9a 400 (Acceptable) / 278; 9b 38 / 37, 1.40 / 0.76 s; Figures 6, 7 and
# 13 the same iterations.  Given in SolverOptions.options, the user's value wins.
MUMPS_DEFAULTS = {"mumps_permuting_scaling": 0, "mumps_scaling": 0}


def mumps_ordering(n_variables: int) -> int:
    """MUMPS ``pivot_order``: 5 (METIS) above :data:`METIS_ABOVE` variables, else 7 (MUMPS's automatic choice)."""
    return 5 if n_variables > METIS_ABOVE else 7


# The filter's ceiling on infeasibility, theta_max = theta_max_fact * max(1, theta_0): IPOPT's
# default 1e4 lets the first steps multiply the infeasibility by 1e4 (a driver or an evader
# pushed through another agent, where the kernels are singular), after which the iterates
# wander.  Guidance, second-order Radau K = 100 (collocation / multiple shooting iterations,
# default -> 1, with the objective scaling below): fig9b 37 / 441 -> 37 / 33, fig9a 117 / 592
# (a spurious optimum) -> 69 / 82, fig10b > 1000 (or spurious) -> 55 / 35, fig7 18 / 17 -> 15 / 17,
# fig8b 36 / 27 -> 41 / 31; but fig8a 64 / 63 -> 133 / 116 (to a J lower by 3e-4 relative; with
# theta_max_fact = 10: 70 / 63, but fig10a then stops at an acceptable level and fig9b by multiple
# shooting takes 66).  Kept at 1: with it every guidance problem of the paper ends in
# Solve_Succeeded.  Stabilisation: 10 (1 makes Figure 14's first steps too short).
THETA_MAX_FACT = {"guidance": 1.0, "stabilization": 10.0}


def problem_defaults(problem) -> dict:
    """IPOPT options gbr sets for this kind of problem (``SolverOptions.options`` override them).

    ``theta_max_fact`` (:data:`THETA_MAX_FACT`); for running-cost guidance (delta_2 = 0), whose
    optima have J ~ 1e-3, ``obj_scaling_factor`` :data:`RUNNING_COST_OBJECTIVE_SCALE`.
    """
    out = {"theta_max_fact": THETA_MAX_FACT[problem.kind]}
    if problem.kind == "guidance" and problem.delta_time == 0:
        out["obj_scaling_factor"] = RUNNING_COST_OBJECTIVE_SCALE
    return out


# Running-cost optima (delta_2 = 0) have J ~ 1e-3 (0.0017 for Figure 10a): IPOPT's Hessian
# regularisation (~1e-4.5 per iteration there) swamps the objective's curvature and the iterates
# creep along a flat valley.  Scaled by 100 (with IPOPT's default theta_max_fact): fig8a 127 -> 64 iterations,
# fig9a 278 -> 117, each to a slightly lower J; with theta_max_fact = 1 fig10a 211 (Acceptable) -> 37.
# By 1000 fig9a ends in a spurious optimum.
RUNNING_COST_OBJECTIVE_SCALE = 100.0


def solver_options(problem, n_variables: int, solver: SolverOptions) -> tuple[dict, dict]:
    """``(nlpsol options, the IPOPT options gbr added)``: ``solver``'s own, then gbr's defaults where
    ``solver.options`` gives none (the MUMPS ordering by size, :data:`MUMPS_DEFAULTS`, :func:`problem_defaults`)."""
    opts = solver.nlpsol_options(problem.model.n_states)
    defaults = {"mumps_pivot_order": mumps_ordering(n_variables), **MUMPS_DEFAULTS, **problem_defaults(problem)}
    added = {key: value for key, value in defaults.items() if f"ipopt.{key}" not in opts}
    opts.update({f"ipopt.{key}": value for key, value in added.items()})
    return opts, added


def build_solver(tr, solver: SolverOptions) -> ca.Function:
    """The IPOPT ``nlpsol`` of a transcription, with structured derivatives unless told otherwise.

    The IPOPT options gbr added are kept in ``tr.ipopt_added`` (summary.json's ``solver.ipopt_defaults``).
    """
    opts, tr.ipopt_added = solver_options(tr.problem, tr.nlp["x"].numel(), solver)
    if solver.derivatives == "structured" and tr.stages:
        jit = bool(solver.jit)
        if jit and not jit_available():
            warnings.warn("jit=True but no C compiler (gcc/cc) on the PATH: evaluating without JIT", RuntimeWarning, stacklevel=3)
            jit = False
        opts.update(nlp_derivatives(tr, hessian=solver.hessian == "exact", parallel=int(solver.parallel), jit=jit))
    return ca.nlpsol("gbr", "ipopt", tr.nlp, opts)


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
    """Re-simulate the optimal controls by CVODES and measure how far the NLP's states are from it.

    ``max_position_error``: the largest gap of any agent's position at the nodes
    between the NLP's states and one simulation of the whole horizon from x0.
    ``max_interval_error``: the same gap when each interval is simulated from
    the NLP's own state at its start -- the transcription's local error alone.
    The two differ when the optimal trajectory is unstable: an open-loop
    re-simulation then drifts away from it however fine the grid (Figure 12's
    drivers pin the evader at the target from both sides, an unstable balance).
    """
    try:
        traj = sol.sample(sol.times)
    except SimulationError as exc:
        return {"max_position_error": float("inf"), "max_interval_error": float("inf"), "error": str(exc)}
    L = sol.layout
    return {"max_position_error": L.position_gap(sol.states, traj.states), "final_position_error": L.position_gap(sol.states[-1], traj.states[-1]),
            "max_interval_error": _interval_error(sol), "integrator": "cvodes"}


def _interval_error(sol: Solution) -> float:
    """Largest position gap at the end of any interval simulated from the NLP's state at its start."""
    X = np.asarray(sol.states, float)
    try:
        ends = simulate_intervals(sol.model, X[:-1], sol.times, np.asarray(sol.kappa_p)[:-1], np.asarray(sol.kappa_c)[:-1])
    except SimulationError:
        return float("inf")
    return sol.layout.position_gap(X[1:], ends)

"""One solve, all settings given: transcribe, build IPOPT, warm-start, solve, verify.

:func:`ocp.solve` fills in the settings (:func:`ocp.solve.recommended`) and calls
:func:`solve_problem`; so does a warm start that solves a reduced problem.
"""

from __future__ import annotations

import time
import warnings

import casadi as ca
import numpy as np

from models import SimulationError, simulate_intervals

from . import blas
from .derivatives import jit_available, nlp_derivatives
from .options import SolverOptions, nlpsol_options
from .solution import ACCEPTABLE_STATUS, Solution
from .warmstart import interval_averages

__all__ = ["solve_problem", "build_solver", "verify", "LOCAL_ERROR_WARNING"]

# Above this local re-simulation error (largest position gap at an interval's end) a solve
# says that its states are not a trajectory of the model.
LOCAL_ERROR_WARNING = 1e-3


def build_solver(tr, solver: SolverOptions, kind_defaults: dict | None = None) -> ca.Function:
    """The IPOPT ``nlpsol`` of a transcription, with structured derivatives unless told otherwise.

    The IPOPT options gbr added are kept in ``tr.ipopt_added`` (summary.json's ``solver.ipopt_defaults``).
    """
    opts, tr.ipopt_added = nlpsol_options(solver, tr.nlp["x"].numel(), kind_defaults)
    if solver.derivatives == "structured" and tr.stages:
        jit = bool(solver.jit)
        if jit and not jit_available():
            warnings.warn("jit=True but no C compiler (gcc/cc) on the PATH: evaluating without JIT", RuntimeWarning, stacklevel=3)
            jit = False
        opts.update(nlp_derivatives(tr, hessian=solver.hessian == "exact", parallel=int(solver.parallel), jit=jit))
    return ca.nlpsol("gbr", "ipopt", tr.nlp, opts)


def solve_problem(problem, method, warm_start, solver: SolverOptions, kind_defaults: dict | None = None, seconds: dict | None = None) -> Solution:
    """Transcribe ``problem`` with ``method``, solve it by IPOPT from ``warm_start``, and verify the result.

    ``kind_defaults``: the IPOPT options for this kind of problem (:func:`ocp.tuning.problem_defaults`),
    which ``solver.options`` override.  Always returns a :class:`Solution`, converged or not.
    """
    seconds = dict(seconds or {})
    t0 = time.perf_counter()
    tr = method.transcribe(problem)
    nlp_solver = build_solver(tr, solver, kind_defaults)
    seconds["build"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    tf0, schedule = warm_start.initial(problem)
    K = int(method.intervals)
    kp0, kc0 = interval_averages(schedule, problem.model, problem.x0, tf0, K)
    w0 = _initial_vector(tr, warm_start, tf0, kp0, kc0)
    seconds["warm_start"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    with blas.solve_threads():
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
    if problem.horizon.free and sol.active_bounds().get("final_time") in ("lower", "upper"):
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

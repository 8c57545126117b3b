"""One solve, all settings given: transcribe, build IPOPT, warm-start, solve, verify.

:func:`ocp.solve` fills in the settings (:func:`ocp.entry.recommended`) and calls
:func:`solve_problem`; so does a warm start that solves a reduced problem, and
:func:`ocp.waypoints.solve_waypoints`.  The node times come from the transcription
(:meth:`ocp.transcription.nlp.Transcription.node_times`): ``linspace(0, t_f, K + 1)``, or a
waypoints problem's phase grid.
"""

from __future__ import annotations

import time
import warnings

import casadi as ca
import numpy as np

from models import SimulationError, simulate_intervals

from . import blas
from .derivatives import jit_available, nlp_derivatives
from .constraints import largest_values
from .evaluation import converged_resimulation
from .options import SolverOptions, nlpsol_options
from .terms import auto_margin
from . import outcome
from .solution import Solution
from .warmstart import grid_averages

__all__ = ["solve_problem", "build_solver", "verify", "finish", "set_margins", "LOCAL_ERROR_WARNING"]

# Above this local re-simulation error (largest position gap at an interval's end) a solve
# says that its states are not a trajectory of the model.
LOCAL_ERROR_WARNING = 1e-3


class _Iterations(ca.Callback):
    """IPOPT's iteration callback: each iteration's objective and constraint violation to ``report``."""

    def __init__(self, n_x: int, n_g: int, report, lbg=None, ubg=None):
        ca.Callback.__init__(self)
        self.n_x, self.n_g, self.report, self.k, self.t0 = n_x, n_g, report, 0, time.perf_counter()
        # The bounds the violation is measured against (a transcription's equalities are 0 <= g <= 0; a user's inequalities g <= 0).
        self.lbg = np.zeros(n_g) if lbg is None else np.asarray(lbg, float)
        self.ubg = np.zeros(n_g) if ubg is None else np.asarray(ubg, float)
        self.construct("gbr_iterations", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = {"f": 1, "x": self.n_x, "lam_x": self.n_x, "g": self.n_g, "lam_g": self.n_g}.get(ca.nlpsol_out(i))
        return ca.Sparsity(0, 0) if n is None else ca.Sparsity.dense(n, 1)

    def eval(self, arg):
        g = np.asarray(arg[ca.nlpsol_out().index("g")]).ravel()
        violation = float(np.max(np.maximum(self.lbg - g, g - self.ubg), initial=0.0)) if g.size else 0.0
        self.report("iteration", iteration=self.k, objective=float(arg[ca.nlpsol_out().index("f")]), infeasibility=violation,
                    elapsed=time.perf_counter() - self.t0)
        self.k += 1
        return [0]


def build_solver(tr, solver: SolverOptions, kind_defaults: dict | None = None, progress=None) -> ca.Function:
    """The IPOPT ``nlpsol`` of a transcription, with structured derivatives unless told otherwise.

    The IPOPT options gbr added are kept in ``tr.ipopt_added`` (summary.json's ``solver.ipopt_defaults``).
    ``progress(event, **info)`` hears of every IPOPT iteration (``"iteration"``).
    """
    opts, tr.ipopt_added = nlpsol_options(solver, tr.nlp["x"].numel(), kind_defaults)
    if progress is not None:
        tr.iteration_callback = _Iterations(tr.nlp["x"].numel(), tr.nlp["g"].numel(), progress, tr.lbg, tr.ubg)  # kept alive with tr
        opts["iteration_callback"] = tr.iteration_callback
    if solver.derivatives == "structured" and tr.stages:
        jit = bool(solver.jit)
        if jit and not jit_available():
            warnings.warn("jit=True but no C compiler (gcc/cc) on the PATH: evaluating without JIT", RuntimeWarning, stacklevel=3)
            jit = False
        opts.update(nlp_derivatives(tr, hessian=solver.hessian == "exact", parallel=int(solver.parallel), jit=jit))
    return ca.nlpsol("gbr", "ipopt", tr.nlp, opts)


def solve_problem(problem, method, warm_start, solver: SolverOptions, kind_defaults: dict | None = None, seconds: dict | None = None,
                  progress=None) -> Solution:
    """Transcribe ``problem`` with ``method``, solve it by IPOPT from ``warm_start``, and verify the result.

    ``kind_defaults``: the IPOPT options for this kind of problem (:func:`ocp.tuning.problem_defaults`),
    which ``solver.options`` override.  ``warm_start.initial(problem)`` gives the time variables
    (t_f, or a waypoints problem's P phase durations) and a schedule.  Always returns a :class:`Solution`, converged or not.
    ``progress(event, **info)``: told of each phase (``"phase"``, name = build, warm start, solve,
    verification) and of each IPOPT iteration (``"iteration"``).
    """
    report = progress or (lambda event, **info: None)
    seconds = dict(seconds or {})
    report("phase", name="build")
    t0 = time.perf_counter()
    tr = method.transcribe(problem)
    nlp_solver = build_solver(tr, solver, kind_defaults, progress)
    seconds["build"] = time.perf_counter() - t0

    report("phase", name="warm start")
    t0 = time.perf_counter()
    warm_start = warm_start.resolve(problem)  # a multi-start solves its starts here and returns the one it chose
    tf0, schedule = warm_start.initial(problem)  # t_f, or a waypoints problem's phase durations
    grid0 = tr.node_times(tf0)
    kp0, kc0 = grid_averages(schedule, problem.model, problem.x0, grid0)
    w0 = _initial_vector(tr, warm_start, tf0, kp0, kc0)
    margins = set_margins(tr, w0)
    seconds["warm_start"] = time.perf_counter() - t0

    report("phase", name="solve")
    t0 = time.perf_counter()
    result = nlp_solver(x0=w0, lbx=tr.variables.lower, ubx=tr.variables.upper, lbg=tr.lbg, ubg=tr.ubg)
    seconds["solve"] = time.perf_counter() - t0
    stats = nlp_solver.stats()
    status = str(stats.get("return_status", "unknown"))
    timing = {k[len("t_wall_"):]: float(v) for k, v in stats.items() if k.startswith("t_wall_nlp_")}
    timing["ipopt_other"] = max(0.0, seconds["solve"] - sum(timing.values()))
    w = np.asarray(result["x"]).ravel()

    blocks = tr.variables.unpack(w)
    times = tr.node_times(tr.durations(w))
    tf = float(times[-1])
    kp = np.vstack([blocks["kappa_p"].T, blocks["kappa_p"][:, -1]])
    kc = np.vstack([blocks["kappa_c"].T, blocks["kappa_c"][:, -1]])
    terms = {k: float(v) for k, v in tr.cost_terms(w=w).items()}
    running_unweighted = terms.pop("running_unweighted")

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
        warnings=[],
        warm_start=warm_start.describe() | _times_used(tf0, grid0),
        raw={"w": w, "lam_g": np.asarray(result["lam_g"]).ravel(), "lam_x": np.asarray(result["lam_x"]).ravel(), "timing": timing,
             "solver": solver.describe() | {"ipopt_defaults": dict(tr.ipopt_added), "blas": blas.status()["active"]}, "n_variables": int(w.size),
             "n_constraints": int(tr.lbg.size), "margins": margins, "multipliers": _multipliers(tr, np.asarray(result["lam_g"]).ravel())},
    )
    report("phase", name="verification")
    return warm_start.settle(finish(sol, solver, seconds))


def finish(sol: Solution, solver: SolverOptions, seconds: dict) -> Solution:
    """Verify a solution (:func:`verify`, timed into ``seconds["verify"]``) and add the warnings every solve gives
    (every transcription and the reduced space end here)."""
    acceptable = outcome.acceptable_warning(sol.status)
    if acceptable:
        sol.warnings.append(acceptable)
        warnings.warn(acceptable, RuntimeWarning, stacklevel=3)
    t0 = time.perf_counter()
    sol.verification = verify(sol) | {"tolerance": float(solver.verify_tolerance)}
    seconds["verify"] = time.perf_counter() - t0
    sol.seconds = seconds
    violated = {name: c for name, c in sol.verification.get("constraints", {}).items() if not c["largest"] <= solver.verify_tolerance}
    if sol.accepted and violated:
        sol.warnings.append("the re-simulation of the controls violates " + ", ".join(
            f"{name} by {c['largest']:.3g} at t = {c['time']:.4g}" for name, c in violated.items())
            + f" (tolerance {solver.verify_tolerance:g}): not verified; more intervals, or a larger margin, keep it between the constraint points")
    elif sol.accepted and not sol.verified:
        if sol.verification.get("converged", True) or "error" in sol.verification:
            sol.warnings.append(f"the solve converged but is not verified: a re-simulation of its controls drifts "
                                f"{sol.verification.get('max_position_error', float('inf')):.3g} from its states (tolerance "
                                f"{solver.verify_tolerance:g}); see verification.max_interval_error (the transcription's own error) "
                                "and docs/outputs.md")
        else:
            runs = sol.verification["convergence"]["runs"]
            sol.warnings.append(f"the solve converged but its verification has not: the re-simulation's gap is {runs[0]['gap']:.4g} at "
                                f"CVODES tolerance {sol.verification['convergence']['tolerances'][0]:g} and {runs[1]['gap']:.4g} at "
                                f"{sol.verification['convergence']['tolerances'][1]:g} (an unstable trajectory amplifies the integrator's "
                                "own error); not verified, see verification.convergence in docs/outputs.md")
    local = sol.verification.get("max_interval_error", 0.0)
    if not local <= LOCAL_ERROR_WARNING:
        sol.warnings.append(f"the transcription's local error is {local:.2g} (> {LOCAL_ERROR_WARNING:g}): the solution is not a trajectory "
                            f"of the model between its nodes (a driver passing an evader faster than the grid resolves?); "
                            f"refine the grid (more intervals) and check the verification")
    sol.warnings.extend(sol.time_bound_notes())
    return sol


def _multipliers(tr, lam_g) -> dict:
    """Each hard constraint's largest multiplier at the solution: positive where it is active (removing it changes the optimum)."""
    return {name: float(np.max(np.abs(lam_g[rows]))) if rows.size else 0.0 for name, rows in tr.constraint_rows().items()}


def set_margins(tr, w0) -> dict:
    """Set each hard path constraint's back-off (:func:`ocp.terms.auto_margin`) column by column, from the warm start's
    largest speed and acceleration of any agent at the column's two nodes and the spacing of its constraint points;
    return ``{term name: the largest margin set}``."""
    stage = next((st for st in tr.stages if st.constraints is not None and st.intervals is not None), None)
    if stage is None:
        return {}
    model, L = tr.problem.model, tr.problem.model.layout
    blocks = tr.variables.unpack(w0)
    X, kp, kc = blocks["X"].T, blocks["kappa_p"].T, blocks["kappa_c"].T
    times = tr.node_times(tr.durations(w0))
    K = len(times) - 1
    rows = np.minimum(np.arange(K + 1), K - 1)
    xdot = np.asarray(model.function().map(K + 1)(X.T, kp[rows].T, kc[rows].T)).T
    speed = np.max(np.linalg.norm(L.positions(xdot), axis=-1), axis=-1)  # the position rows of xdot are the velocities
    accel = np.max(np.linalg.norm(L.velocities(xdot), axis=-1), axis=-1)
    k = np.asarray(stage.intervals, np.int64)
    spacing = tr.point_spacing * (times[k + 1] - times[k]) * np.asarray(stage.params[0], float)
    v, a = np.maximum(speed[k], speed[k + 1]), np.maximum(accel[k], accel[k + 1])
    per, out = stage.constraints.size, {}
    for term, local in stage.constraints.blocks:
        margin = np.array([auto_margin(term, d, s, c) for d, s, c in zip(spacing, v, a)])
        for p in range(stage.points):
            idx = stage.rows[stage.n_equalities + p * per + np.arange(per)[local]]  # (rows of the term, columns)
            finite = np.isfinite(tr.ubg[idx])
            tr.ubg[idx] = np.where(finite, -margin[None, :], tr.ubg[idx])
        out[term.name] = float(np.max(margin))
    return out


def _times_used(tf0, grid0) -> dict:
    """The warm start's final time (and a waypoints problem's phase durations), for ``Solution.warm_start``."""
    durations = np.atleast_1d(np.asarray(tf0, float)).ravel()
    out = {"final_time_used": float(grid0[-1])}
    if durations.size > 1:
        out["durations_used"] = durations.tolist()
    return out


def _initial_vector(tr, warm_start, tf0, kp0, kc0) -> np.ndarray:
    if warm_start.simulated:
        try:
            return tr.initial_guess(tf0, kp0, kc0, guide=lambda ts, X: warm_start.guide_states(tr.problem, ts, X))
        except SimulationError as exc:
            raise ValueError(f"the warm start cannot be simulated ({exc}); choose another warm_start") from None
    values = {name: np.zeros(b.symbol.shape) for name, b in tr.variables.blocks.items()}
    for name in ("X", "Z"):
        if name in values:
            values[name] = np.tile(tr.problem.x0[:, None], (1, values[name].shape[1]))
    values.update({"kappa_p": kp0, "kappa_c": kc0, tr.time_block: np.reshape(np.asarray(tf0, float), tr.variables.shape(tr.time_block))})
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
    ``resimulated``: the cost terms, final error, miss and reached of the re-simulation
    (:func:`ocp.evaluation.resimulated`): the solution judged by its controls.
    ``converged``: the re-simulation does not move as CVODES's tolerance is tightened (``convergence``,
    :func:`ocp.evaluation.converged_resimulation`); a solve whose re-simulation has not converged is not verified.
    ``waypoint_misses`` (waypoints problems): the re-simulated barycenter's distance
    to each waypoint at its arrival time.
    """
    try:
        run = converged_resimulation(sol)
    except SimulationError as exc:
        return {"max_position_error": float("inf"), "max_interval_error": float("inf"), "converged": False, "error": str(exc)}
    traj, L = run["trajectory"], sol.layout
    out = {"max_position_error": run["gap"], "final_position_error": L.position_gap(sol.states[-1], traj.states[-1]),
           "max_interval_error": _interval_error(sol), "integrator": "cvodes", "resimulated": run["numbers"],
           "converged": bool(run["convergence"]["converged"]), "convergence": run["convergence"]}
    ends = sol.phase_ends
    if ends is not None:  # waypoints: the re-simulated barycenter's distance to each waypoint at its arrival time
        misses = np.linalg.norm(traj.barycenter()[ends] - sol.problem.waypoints, axis=1)
        out["waypoint_misses"] = [float(m) for m in misses]
    if sol.problem.hard_constraints:
        out["constraints"] = constraint_check(sol)
        for name, value in sol.raw.get("multipliers", {}).items():
            if name in out["constraints"]:
                out["constraints"][name]["multiplier"] = value
    return out


# Re-simulated rows per control interval at which the hard path constraints are checked (one CVODES run per interval:
# the rows do not change the trajectory, :mod:`models.simulation`).
CHECK_ROWS = 32


def constraint_check(sol) -> dict:
    """Each hard constraint's largest value on the re-simulation of the controls (:func:`ocp.constraints.largest_values`),
    path constraints checked at :data:`CHECK_ROWS` rows per control interval (one CVODES run per interval: the rows do not
    change the trajectory); ``largest`` is g without its back-off, so a positive value is a violation
    (:func:`ocp.outcome.verified` allows the verify tolerance)."""
    times = np.asarray(sol.times, float)
    grid = np.concatenate([times[:1]] + [np.linspace(a, b, CHECK_ROWS + 1)[1:] for a, b in zip(times[:-1], times[1:])])
    return largest_values(sol.problem, sol.sample(grid))


def _interval_error(sol: Solution) -> float:
    """Largest position gap at the end of any interval simulated from the NLP's state at its start."""
    X = np.asarray(sol.states, float)
    try:
        ends = simulate_intervals(sol.model, X[:-1], sol.times, np.asarray(sol.kappa_p)[:-1], np.asarray(sol.kappa_c)[:-1])
    except SimulationError:
        return float("inf")
    return sol.layout.position_gap(X[1:], ends)

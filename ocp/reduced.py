"""The reduced space (single shooting): a herd's problem solved over its controls (and t_f) alone.

A fixed-horizon problem (stabilisation) has only box constraints on its controls, and a guidance
problem only those and the bounds of its free final time, so their true unknowns are the ``2 M K``
control values (and t_f); the states of all ``M + N`` agents follow from them by integration
(:mod:`ocp.rollout`).  :func:`solve_single_shooting` solves the bound-constrained problem by IPOPT with a
limited-memory (L-BFGS) Hessian from the warm start's controls, the objective and its gradient (the C
discrete adjoint of :mod:`ocp.adjoint`, or CasADi's reverse mode through :class:`ocp.rollout.Rollout`)
handed to it through a callback; the discretisation is chosen by an error estimate (:func:`discretisation`).
The settings are :class:`ocp.methods.SingleShooting` (``[method] transcription = "single-shooting"``).  Why
this route and not another: docs/large-herds.md has each route's measured cost per iteration, iterations and J.

Nothing here is compiled or evaluated at import.
"""

from __future__ import annotations

import time
from dataclasses import replace

import casadi as ca
import numpy as np

from . import adjoint, blas
from .costs import TERM_NAMES
from .engine import _Iterations, finish
from .methods import LBFGS_MEMORY, MAX_GRADING, MAX_SUBSTEPS, SingleShooting
from .options import VERIFY_TOLERANCE, nlpsol_options
from .outcome import ACCEPTED_STATUSES
from .problem import GuidanceProblem
from .solution import Solution
from .warmstart import grid_averages

__all__ = ["SingleShooting", "solve_single_shooting", "discretisation", "ipopt_options", "IPOPT_DEFAULTS", "LBFGS_MEMORY"]


# The discretisation error that :func:`discretisation` accepts, as a fraction of the verification tolerance
# (ocp.options.VERIFY_TOLERANCE).  Before the solve, on the warm start's controls: room for the optimum's
# trajectory to amplify the error more.  After it, on the optimum's own: room only for the estimate's error
# against the drift the verification then measures (docs/large-herds.md compares them); a re-solve costs
# about as many iterations as the solve, so it is not spent on an optimum that verifies.
REFINE_FRACTION = 0.25
OPTIMUM_FRACTION = 0.5
# Re-solves after a refinement from the optimum's controls (each from the last optimum, with IPOPT's initial barrier
# parameter at RESOLVE_MU unless solver.options set mu_init: the default 0.1 would push the optimum away from its bounds).
MAX_RESOLVES = 2
RESOLVE_MU = 1e-4
# One more halving of the first interval is kept when it cuts the estimate at least by this factor.  Where the error is
# the first interval's, a halving cuts it 16-fold once the transient is resolved (RK4), 2-fold while it is not (the
# error then falls like the first step); where it is made elsewhere, a halving leaves it as it was.
GRADING_HELPS = 0.75

# The reduced space's own IPOPT settings; a key of solver.options overrides its entry.  acceptable_iter = 0: IPOPT
# ends only at the requested tolerance (the limited-memory steps reach its acceptable level first, and it stopped
# there: Solved_To_Acceptable_Level); the extended augmented system costs less per iteration than the default
# Sherman-Morrison update (docs/large-herds.md has both measurements).
IPOPT_DEFAULTS = {"acceptable_iter": 0, "limited_memory_aug_solver": "extended"}


def _evaluator(problem, method: SingleShooting, substeps: int, grading: int):
    """The evaluator ``method`` asks for, on this discretisation (:func:`ocp.adjoint.evaluator`)."""
    if not method.compiled:
        return adjoint.CasadiEvaluator(problem, method.intervals, substeps, grading, compiled=False)
    return adjoint.evaluator(problem, method.intervals, substeps, grading, method.evaluator)


def discretisation(problem, method: SingleShooting, U0, tf0=None, rollout=None, fraction: float = REFINE_FRACTION) -> tuple[int, int, dict]:
    """``(substeps, grading, record)``: the discretisation that the controls ``U0`` (and ``tf0``) say is fine enough.

    The error estimate of a rollout with m substeps and grading g is the largest gap of any agent's position at the
    nodes between it and the rollout with 2 m substeps (RK4's error falls 16-fold: the gap is 15/16 of the error).
    Starting from the method's own (m, g), while the estimate is above ``fraction`` of the verification
    tolerance: one more halving of the first interval where that cuts the estimate by :data:`GRADING_HELPS` (agents
    that start close: the error is made in the first interval's transient), else twice the substeps.  ``rollout(m, g, U, tf)``
    gives the node states (default: the method's evaluator).  ``record``: the estimates tried, what was chosen and why.
    """
    m, g = int(method.substeps), int(method.grading(problem))
    target = float(fraction) * VERIFY_TOLERANCE
    if rollout is None:
        def rollout(m_, g_, U_, tf_):
            return _rollout_evaluator(problem, method, m_, g_).rollout(U_, tf_)[0]
    L = problem.model.layout
    cache = {}

    def estimate(m_, g_):
        if (m_, g_) not in cache:
            a = rollout(m_, g_, U0, tf0)
            b = rollout(2 * m_, g_, U0, tf0)
            cache[(m_, g_)] = L.position_gap(a, b) if np.all(np.isfinite(a)) and np.all(np.isfinite(b)) else float("inf")
        return cache[(m_, g_)]

    tried = [{"substeps": m, "start_grading": g, "estimate": estimate(m, g)}]
    if not method.refine:
        return m, g, {"target": target, "tried": tried, "refined": False}
    E = tried[-1]["estimate"]
    while E > target:
        if g < MAX_GRADING:
            Eg = estimate(m, g + 1)
            tried.append({"substeps": m, "start_grading": g + 1, "estimate": Eg})
            if Eg <= GRADING_HELPS * E:
                g, E = g + 1, Eg
                continue
        if 2 * m > MAX_SUBSTEPS:
            break
        m *= 2
        E = estimate(m, g)
        tried.append({"substeps": m, "start_grading": g, "estimate": E})
    return m, g, {"target": target, "tried": tried, "refined": True, "met": bool(E <= target)}


def _rollout_evaluator(problem, method, substeps, grading):
    """An evaluator for rollouts only (the refinement's): the compiled one, or CasADi's without its gradient."""
    if method.compiled and method.evaluator == "compiled":
        ev = adjoint.evaluator(problem, method.intervals, substeps, grading, "compiled")
        if ev.kind == "compiled":
            return ev
    return adjoint.CasadiEvaluator(problem, method.intervals, substeps, grading, compiled=False, gradient=False)


def _projected_gradient(U, grad, lower, upper) -> float:
    """The first-order optimality error of a box-constrained problem, unscaled: ``max |P(U - grad) - U|`` (0 at a KKT point)."""
    return float(np.max(np.abs(np.clip(U - grad, lower, upper) - U))) if U.size else 0.0


class _Objective:
    """J and its gradient for IPOPT, each kept for the last point it was asked at: IPOPT asks for f at each trial
    point of its line search and for grad_f at the accepted one, so f runs the forward sweep alone and grad_f, at
    the same point, only the reverse sweep (the compiled evaluator keeps the forward sweep's tape).  The point is
    the controls stacked column by column, then (guidance) t_f."""

    def __init__(self, ev, shape: tuple[int, int]):
        self.ev, self.shape, self.n_u = ev, shape, shape[0] * shape[1]
        self.last_value, self.last_grad, self.evaluations, self.gradients = None, None, 0, 0

    def set_start(self, x0, final_time: float | None = None) -> None:
        """Evaluate from ``x0`` (an MPC step's measured state) from now on; the kept values were another start's."""
        self.ev.set_start(x0, final_time)
        self.last_value = self.last_grad = None

    def split(self, w: np.ndarray):
        U = w[: self.n_u].reshape(self.shape, order="F")
        return U, (float(w[self.n_u]) if self.ev.guidance else None)

    def value(self, w: np.ndarray) -> float:
        w = np.asarray(w, float).ravel()
        if self.last_grad is not None and np.array_equal(self.last_grad[0], w):
            return self.last_grad[1]
        if self.last_value is None or not np.array_equal(self.last_value[0], w):
            self.last_value = (w.copy(), float(self.ev.value(*self.split(w))))
            self.evaluations += 1
        return self.last_value[1]

    def at(self, w: np.ndarray):
        """``(J, gradient)`` at ``w``."""
        w = np.asarray(w, float).ravel()
        if self.last_grad is None or not np.array_equal(self.last_grad[0], w):
            U, tf = self.split(w)
            J, gU, gtf = self.ev.value_grad(U, tf)
            g = gU.ravel(order="F") if gtf is None else np.concatenate([gU.ravel(order="F"), [gtf]])
            self.last_grad = (w.copy(), float(J), g)
            self.gradients += 1
        return self.last_grad[1], self.last_grad[2]


class _Value(ca.Callback):
    """J as a CasADi function of the stacked unknowns; its Jacobian (the gradient) is :class:`_Gradient`."""

    def __init__(self, objective: _Objective, n: int):
        ca.Callback.__init__(self)
        self.objective, self.n = objective, n
        self.construct("gbr_reduced_J", {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, arg):
        return [self.objective.value(arg[0])]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self.gradient = _Gradient(self.objective, self.n, name, opts)  # kept alive with the objective
        return self.gradient


class _Gradient(ca.Callback):
    """The Jacobian of :class:`_Value` (inputs: the unknowns and J's nominal value; output: the 1 x n gradient)."""

    def __init__(self, objective: _Objective, n: int, name: str, opts: dict):
        ca.Callback.__init__(self)
        self.objective, self.n = objective, n
        self.construct(name, {**opts, "enable_fd": False})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1) if i == 0 else ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, self.n)

    def eval(self, arg):
        return [ca.DM(self.objective.at(arg[0])[1]).T]


def _bounds(problem, M: int, K: int):
    """Lower and upper bounds of the unknowns: the controls column by column, then (guidance) t_f."""
    c = problem.controls
    lower = np.concatenate([np.full((M, K), c.pursuit[0]), np.full((M, K), c.circumvention[0])]).ravel(order="F")
    upper = np.concatenate([np.full((M, K), c.pursuit[1]), np.full((M, K), c.circumvention[1])]).ravel(order="F")
    if isinstance(problem, GuidanceProblem):
        lo, hi = problem.horizon.bounds if problem.horizon.free else (problem.horizon.final_time,) * 2
        lower, upper = np.append(lower, lo), np.append(upper, hi)
    return lower, upper


def ipopt_options(solver, method: SingleShooting, n_variables: int) -> tuple[dict, dict]:
    """``(nlpsol options, the IPOPT options gbr added)`` of a reduced-space solve: ``solver``'s, then :data:`IPOPT_DEFAULTS`
    and the L-BFGS memory where ``solver.options`` give none; the Hessian is always limited-memory here."""
    opts, added = nlpsol_options(solver, n_variables, IPOPT_DEFAULTS | {"limited_memory_max_history": int(method.memory)})
    opts |= {"ipopt.hessian_approximation": "limited-memory", "expand": False}
    return opts, added


def solve_single_shooting(problem, method: SingleShooting, warm_start, solver, seconds: dict | None = None, progress=None):
    """Solve ``problem`` in the reduced space of its controls (and t_f) by IPOPT (limited-memory Hessian), from ``warm_start``; verify as every solve.

    The only constraints are the unknowns' bounds; ``solver``'s ``max_iter``, ``tol`` and IPOPT
    ``options`` apply as to any solve (its ``hessian`` is always limited-memory here: an exact reduced
    Hessian costs about five gradients per direction, docs/large-herds.md).  With ``method.refine`` the
    discretisation is refined from the warm start's controls before the solve, and again from the
    optimum's after it, re-solving from the optimum when that refines it (:func:`discretisation`; at most
    :data:`MAX_RESOLVES` times): an unstable optimal trajectory amplifies RK4's error more than the warm
    start's does.  The reported states and cost are those of the optimum's controls clipped to their
    bounds (IPOPT's ``bound_relax_factor`` lets them out by about 1e-8).
    """
    method.check(problem, solver)
    report = progress or (lambda event, **info: None)
    seconds = dict(seconds or {})
    model = problem.model
    M, K = model.n_drivers, int(method.intervals)
    guidance = isinstance(problem, GuidanceProblem)

    report("phase", name="build")
    t0 = time.perf_counter()
    method = replace(method, start_grading=method.grading(problem))  # resolved once: the automatic rule linearises the herd's dynamics
    lower, upper = _bounds(problem, M, K)
    n = lower.size
    opts, added = ipopt_options(solver, method, n)
    callback = _Iterations(n, 0, progress) if progress is not None else None
    if callback is not None:
        opts["iteration_callback"] = callback
    if method.compiled and method.evaluator == "compiled":
        _rollout_evaluator(problem, method, method.substeps, method.start_grading)  # the library is built (or loaded) within the build phase
    seconds["build"] = time.perf_counter() - t0

    report("phase", name="warm start")
    t0 = time.perf_counter()
    warm_start = warm_start.resolve(problem)
    tf0, schedule = warm_start.initial(problem)
    tf0 = float(np.clip(float(np.atleast_1d(tf0)[0]), lower[-1], upper[-1])) if guidance else None
    grid = method.state_times(tf0 if guidance else problem.final_time)
    kp0, kc0 = grid_averages(schedule, model, problem.x0, grid)
    U0 = np.vstack([kp0, kc0])
    substeps, grading, record = discretisation(problem, method, U0, tf0)
    seconds["warm_start"] = time.perf_counter() - t0

    w = np.clip(np.concatenate([U0.ravel(order="F")] + ([[tf0]] if guidance else [])), lower, upper)
    runs, iterations, seconds["solve"] = [], 0, 0.0
    while True:
        t0 = time.perf_counter()
        ev = _evaluator(problem, method, substeps, grading)
        objective = _Objective(ev, (2 * M, K))
        value = _Value(objective, n)
        x = ca.MX.sym("w", n)
        nlp = ca.nlpsol("gbr_single_shooting", "ipopt", {"x": x, "f": value(x)}, opts)
        seconds["build"] += time.perf_counter() - t0

        report("phase", name="solve")
        t_solve = time.perf_counter()
        result = nlp(x0=w, lbx=lower, ubx=upper)
        stats = nlp.stats()
        status = str(stats.get("return_status", "unknown"))
        iterations += int(stats.get("iter_count", 0))
        # IPOPT's bound_relax_factor lets the unknowns leave their bounds by ~1e-8: the solution is the clipped point.
        w = np.clip(np.asarray(result["x"], float).ravel(), lower, upper)
        U_opt, tf = objective.split(w)
        runs.append({"substeps": int(substeps), "start_grading": int(grading), "status": status, "iterations": int(stats.get("iter_count", 0)),
                     "evaluations": int(objective.evaluations), "gradients": int(objective.gradients)})
        again = None
        if method.refine and status in ACCEPTED_STATUSES:
            again = discretisation(problem, replace(method, substeps=substeps, start_grading=grading), U_opt, tf, fraction=OPTIMUM_FRACTION)
            runs[-1]["estimate"] = again[2]["tried"][0]["estimate"]  # the optimum's own
        seconds["solve"] += time.perf_counter() - t_solve
        if again is None or again[:2] == (substeps, grading) or len(runs) > MAX_RESOLVES:
            break
        substeps, grading = again[:2]
        if "ipopt.mu_init" not in opts:  # the re-solve starts at an optimum: a small barrier keeps it there
            opts = opts | {"ipopt.mu_init": RESOLVE_MU}
    t_solve = time.perf_counter()
    error = _projected_gradient(w, objective.at(w)[1], lower, upper)  # IPOPT's own measure is scaled; this one is not
    X, T = ev.rollout(U_opt, tf)
    names = TERM_NAMES[problem.kind]
    terms = {"total": float(T[0] + T[1] + T[2])} | {name: float(v) for name, v in zip(names[:3], T[:3])}
    times = method.state_times(tf if guidance else problem.final_time)
    kp, kc = U_opt[:M].T, U_opt[M:].T
    used = replace(method, substeps=int(substeps), start_grading=int(grading))
    evaluations, gradients = sum(r["evaluations"] for r in runs), sum(r["gradients"] for r in runs)
    sol = Solution(
        problem=problem, method=used, times=times, states=X, kappa_p=np.vstack([kp, kp[-1:]]), kappa_c=np.vstack([kc, kc[-1:]]),
        final_time=float(times[-1]), cost=terms, running_unweighted=float(T[3]), status=status, iterations=iterations,
        seconds=seconds, warnings=[], warm_start=warm_start.describe() | {"final_time_used": float(grid[-1])},
        raw={"w": w, "lam_g": np.zeros(0), "lam_x": np.asarray(result["lam_x"], float).ravel(), "n_variables": int(n), "n_constraints": 0,
             "optimality_error": error, "discretisation": record | {"substeps": int(substeps), "start_grading": int(grading), "solves": runs},
             "timing": {"evaluations": float(evaluations), "gradients": float(gradients),
                        "seconds_per_evaluation": seconds["solve"] / max(1, evaluations), "evaluator": ev.kind},
             "solver": solver.describe() | {"hessian": "limited-memory", "limited_memory_max_history": int(method.memory), "ipopt_defaults": dict(added),
                                            "blas": blas.status()["active"]}},
    )
    seconds["solve"] += time.perf_counter() - t_solve  # the rollout of the optimum included, as the phase display counts it
    report("phase", name="verification")
    return warm_start.settle(finish(sol, solver, seconds))

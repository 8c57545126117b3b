"""Reduced-space (single-shooting) building blocks: the states as a function of the controls.

A fixed-horizon problem (stabilisation) has only box constraints on its controls, so its
true unknowns are the ``2 M K`` control values; the states of all ``M + N`` agents follow
from them by integration.  This module writes that map so that it stays cheap for herds:

* the pairwise forces as ``N x N`` (and ``M x N``, ``M x M``) matrix operations on MX
  (one matrix node per operation instead of one scalar node per pair: five times cheaper
  to evaluate than the model's straight-line SX at 4 x 64, and small enough to compile);
* one RK4 interval (``substeps`` steps, the same scheme and graded first interval as
  :class:`ocp.methods.MultipleShooting`, so the discrete problems are the same) as a
  function, rolled over the intervals by ``mapaccum``;
* the cost's quadrature by the same RK4 stages.

:class:`SingleShooting` is the solve mode built on it (``[method] transcription = "single-shooting"``):
the 2 M K controls are the only unknowns, the gradient is CasADi's reverse mode through the
rollout (generated as C and compiled when the solve starts, :func:`ocp.derivatives.compile_function`),
and the bound-constrained problem is solved by IPOPT with a limited-memory (L-BFGS) Hessian from the
warm start's controls, the compiled gradient handed to it through a callback.
Why this route and not another: docs/large-herds.md has each route's measured cost per iteration,
iterations and J.

Nothing here is compiled or evaluated at import.
"""

from __future__ import annotations

import subprocess
import time
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from models.rk4 import rk4_step

from .derivatives import compile_function, jit_available
from .engine import _Iterations, finish
from .options import check_ipopt_options
from .methods import TERM_NAMES, MultipleShooting, stage_cost_function, start_fractions
from .problem import StabilizationProblem
from .solution import Solution
from .warmstart import grid_averages

__all__ = ["pair_rhs", "inverse_square_polynomial", "interval_step", "Rollout", "SingleShooting", "solve_single_shooting", "LBFGS_MEMORY"]


# Values of s = 1 / r^2 at which a kernel is fitted, and others at which the fit is checked.
_FIT_S = np.linspace(0.2, 5.0, 9)
_CHECK_S = np.array([0.03, 0.7, 3.3, 40.0, 400.0])


def inverse_square_polynomial(kernel, degree: int = 4):
    """Coefficients ``c`` with ``kernel(r) = sum_p c_p r^(-2 p)`` (p = 0 .. degree), or None when it is not such a polynomial.

    The paper's kernels are (1/r^2, psi_e = 10 (0.1^2/r^2 - 0.1^4/r^4), ...): written in
    s = 1/r^2 they need no square root and no pow() per pair, which is most of the cost of an
    N x N evaluation.  Found by fitting at a few distances and checking the fit far outside them,
    so a kernel of another form keeps its own expression (:func:`_kernel_of_r2`).
    """
    def values(s):
        return np.array([float(kernel(1.0 / np.sqrt(v))) for v in s])

    c = np.polynomial.polynomial.polyfit(_FIT_S, values(_FIT_S), degree)
    c[np.abs(c) < 1e-9 * np.max(np.abs(c))] = 0.0
    exact = values(_CHECK_S)
    if not np.allclose(np.polynomial.polynomial.polyval(_CHECK_S, c), exact, rtol=1e-9, atol=0):
        return None
    return c


def _kernel_of_r2(kernel):
    """``r2 -> kernel(sqrt(r2))``: a polynomial in ``1 / r2`` (Horner) where the kernel is one, else the kernel itself."""
    c = inverse_square_polynomial(kernel)
    if c is None:
        return lambda r2: kernel(ca.sqrt(r2))
    top = int(np.max(np.nonzero(c)[0])) if np.any(c) else 0

    def value(r2):
        if top == 0:
            return float(c[0])
        s = 1 / r2
        v = float(c[top])
        for p in range(top - 1, -1, -1):
            v = v * s + float(c[p]) if c[p] != 0 else v * s
        return v

    return value


def _incidence(rows, signs, n_rows: int) -> ca.DM:
    """The constant sparse ``(n_rows, P)`` matrix that adds pair p's force, times ``signs[k][p]``, to agent ``rows[k][p]``."""
    P = len(rows[0])
    r = np.concatenate([np.asarray(rw, np.int64) for rw in rows])
    c = np.concatenate([np.arange(P)] * len(rows))
    v = np.concatenate([np.broadcast_to(np.asarray(sg, float), (P,)) for sg in signs])
    return ca.DM.triplet(r.tolist(), c.tolist(), ca.DM(v), n_rows, P)


def pair_rhs(model) -> ca.Function:
    """``rhs(x, kappa_p, kappa_c) -> xdot`` of the herding model (MX) on lists of pairs, each pair once.

    The equations of :meth:`models.HerdingModel.rhs` (the tests check it against it), written so that
    the cost does not grow with the number of expression nodes: every pair kind (evader--evader,
    driver--evader, driver--driver) is a handful of vector operations over all its pairs, and the
    forces are summed onto the agents by constant sparse incidence matrices.  Generated C is then a
    few loops whatever N is, and the kernels in ``1 / r^2`` need no square root or pow() per pair.
    """
    M, N, k = model.n_drivers, model.n_evaders, model.kernels
    A = M + N
    f_d, f_e, psi_d, psi_e = (_kernel_of_r2(fn) for fn in (k.f_d, k.f_e, k.psi_d, k.psi_e))
    x, kp, kc = ca.MX.sym("x", model.n_states), ca.MX.sym("kappa_p", M), ca.MX.sym("kappa_c", M)
    agents = np.arange(A)

    def coord(who, c):  # entry c (0, 1: position; 2, 3: velocity) of the agents ``who``
        return x[(4 * np.asarray(who, np.int64) + c).tolist()]

    vx, vy = coord(agents, 2), coord(agents, 3)
    nu = ca.DM(np.concatenate([model.driver_friction, model.evader_friction]))
    ax, ay = -nu * vx, -nu * vy
    # The drivers' pursuit of the barycenter and their circumvention.
    ev = np.arange(M, A)
    wx = coord(np.arange(M), 0) - ca.sum1(coord(ev, 0)) / N
    wy = coord(np.arange(M), 1) - ca.sum1(coord(ev, 1)) / N
    pull = kp * f_d(wx * wx + wy * wy)
    own = _incidence([np.arange(M)], [1.0], A)
    ax, ay = ax + ca.mtimes(own, -pull * wx - kc * wy), ay + ca.mtimes(own, -pull * wy + kc * wx)
    blocks = []
    if M > 1:  # a_j -= (1/M) psi_d (d_l - d_j), a_l += the same
        j, l = np.triu_indices(M, 1)
        blocks.append((j, l, lambda r2: psi_d(r2) / M, _incidence([j, l], [-1.0, 1.0], A)))
    j, i = np.meshgrid(np.arange(M), np.arange(N), indexing="ij")  # a_i -= (1/M) f_e (d_j - e_i)
    blocks.append((M + i.ravel(), j.ravel(), lambda r2: f_e(r2) / M, _incidence([M + i.ravel()], [-1.0], A)))
    if model.flocking and N > 1:  # a_i += (1/N) psi_e (e_m - e_i), a_m -= the same
        i, m = np.triu_indices(N, 1)
        blocks.append((M + i, M + m, lambda r2: psi_e(r2) / N, _incidence([M + i, M + m], [1.0, -1.0], A)))
    for first, second, kernel, C in blocks:
        dx, dy = coord(second, 0) - coord(first, 0), coord(second, 1) - coord(first, 1)
        strength = kernel(dx * dx + dy * dy)
        ax, ay = ax + ca.mtimes(C, strength * dx), ay + ca.mtimes(C, strength * dy)
    # xdot in the layout's order: (vx, vy, ax, ay) of each agent.
    stacked = ca.vertcat(vx, vy, ax, ay)
    order = np.ravel(np.arange(4)[None, :] * A + agents[:, None])  # xdot[4 a + c] = stacked[c A + a]
    return ca.Function("pair_rhs", [x, kp, kc], [stacked[order.tolist()]], ["x", "kappa_p", "kappa_c"], ["xdot"])


def interval_step(problem, substeps: int) -> ca.Function:
    """``(x, [kappa_p; kappa_c; h]) -> (x_next, terms)``: one interval of ``substeps`` RK4 steps (SX).

    The scheme of :class:`ocp.methods.MultipleShooting` (:func:`models.rk4.rk4_step`, the cost by the
    same stages); ``terms`` are the interval's cost terms (``ocp.methods.TERM_NAMES["stabilization"]``).
    """
    model = problem.model
    M = model.n_drivers
    f, l = pair_rhs(model), stage_cost_function(problem)
    x, u = ca.MX.sym("x", model.n_states), ca.MX.sym("u", 2 * M + 1)
    kp, kc, h = u[:M], u[M : 2 * M], u[2 * M]
    dt = h / int(substeps)
    xk, q = x, 0
    for _ in range(int(substeps)):
        xk, dq = rk4_step(f, xk, kp, kc, dt, quadrature=l)
        q = q + dq
    kc2 = ca.sumsqr(kc) / M
    terms = ca.vertcat(q[0], q[1], problem.running_weight * h * kc2, h * kc2)
    return ca.Function("interval", [x, u], [xk, terms], ["x", "u"], ["x_next", "terms"])


class Rollout:
    """The states and cost of a stabilisation problem as functions of its controls alone.

    Columns are the integration pieces: the ``g + 1`` graded pieces of the first interval (one
    control value, lengths ``h start_fractions(g)``), then intervals 1 .. K-1.

    Attributes
    ----------
    U : MX (2 M, K), the controls (kappa_p rows, then kappa_c rows)
    states : MX (n_x, K + 1), the states at the nodes
    terms : MX (4,), the cost terms summed over the horizon
    total : MX, J
    """

    def __init__(self, problem, intervals: int, substeps: int, grading: int):
        model = problem.model
        M, K, g = model.n_drivers, int(intervals), int(grading)
        h = problem.final_time / K
        step = interval_step(problem, substeps)
        fractions = np.concatenate([start_fractions(g), np.ones(K - 1)])
        control = np.concatenate([np.zeros(g + 1, dtype=np.int64), np.arange(1, K)])
        self.U = ca.MX.sym("U", 2 * M, K)
        cols = ca.vertcat(self.U[:, control.tolist()], ca.DM(h * fractions).T)
        X, T = step.mapaccum("rollout", len(control))(ca.DM(problem.x0), cols)
        self.states = ca.horzcat(ca.DM(problem.x0), X[:, list(range(g, g + K))])  # column g + k - 1 ends interval k - 1
        self.terms = ca.sum2(T)
        self.total = self.terms[0] + self.terms[1] + self.terms[2]
        self.grading, self.intervals, self.substeps = g, K, int(substeps)


# The L-BFGS memory (pairs of steps kept; IPOPT's limited_memory_max_history).  Measured with scipy's
# L-BFGS-B from the barycenter's controls on Figure 14's set-up at 4 x 4: the default 10 took 245
# iterations, 50 took 142, 200 took 131 (docs/large-herds.md).
LBFGS_MEMORY = 200

# RK4's stability interval on the negative real axis (|1 + z + z^2/2 + z^3/6 + z^4/24| <= 1 for -2.785 <= z <= 0).
RK4_STABLE = 2.78



@dataclass(frozen=True)
class SingleShooting:
    """Reduced space (single shooting) for fixed-horizon problems: only the controls are unknowns.

    The states are the RK4 rollout of the controls (:class:`Rollout`, the scheme of
    :class:`ocp.methods.MultipleShooting` with the same ``substeps`` and graded first interval, so
    both reach the same discrete optimum).  For herds: the unknowns stay ``2 M K`` whatever N is,
    and one gradient costs a few rollouts, ``O(K N^2)``, where collocation factorises dense
    ``(d n_x)^2`` blocks per interval.  Stabilisation only (a free final time or waypoints have
    more than box constraints).

    Parameters
    ----------
    intervals : int
        K, control intervals (piecewise-constant controls).
    substeps : int
        RK4 steps per interval.
    start_grading : int or None
        Halvings of the first interval (None: as :meth:`ocp.methods.MultipleShooting.grading`).
    memory : int
        The L-BFGS memory (:data:`LBFGS_MEMORY`, IPOPT's ``limited_memory_max_history``).
    compiled : bool
        Generate C for the objective and gradient and compile it with the system compiler when the
        solve starts (about 5 s; falls back to CasADi's virtual machine, with a warning, without one).
    """

    intervals: int = 100
    substeps: int = 4
    start_grading: int | None = None
    memory: int = LBFGS_MEMORY
    compiled: bool = True

    name = "single-shooting"

    def __post_init__(self):
        self.shooting()  # the discretisation's own checks (intervals, substeps, start_grading)
        if int(self.memory) < 1:
            raise ValueError(f"memory = {self.memory} must be >= 1 (L-BFGS pairs)")

    def describe(self) -> dict:
        out = {"transcription": self.name, "intervals": int(self.intervals), "substeps": int(self.substeps), "memory": int(self.memory)}
        if self.start_grading is not None:
            out["start_grading"] = int(self.start_grading)
        return out

    def with_intervals(self, intervals: int) -> "SingleShooting":
        return SingleShooting(int(intervals), self.substeps, self.start_grading, self.memory, self.compiled)

    def shooting(self) -> MultipleShooting:
        """The multiple-shooting transcription of the same discretisation."""
        return MultipleShooting(int(self.intervals), int(self.substeps), "rk4", self.start_grading)

    def grading(self, problem) -> int:
        return self.shooting().grading(problem)

    def state_times(self, final_time: float) -> np.ndarray:
        return np.linspace(0.0, final_time, int(self.intervals) + 1)

    def check(self, problem, solver=None) -> None:
        """Refuse a problem this mode cannot solve, or IPOPT options it would ignore (one line, before anything is built)."""
        if not isinstance(problem, StabilizationProblem):
            raise ValueError(f"transcription single-shooting solves fixed-horizon stabilisation problems; this is a {problem.kind} problem: "
                             "use collocation or multiple-shooting")
        # RK4 is stable on the friction modes (rate nu) only for nu dt <= 2.78: beyond, the rollout blows up
        # (J ~ 1e165 from any start) and no optimizer can repair it.
        nu = max(problem.model.driver_friction + problem.model.evader_friction)
        dt = problem.final_time / int(self.intervals) / int(self.substeps)
        if nu * dt > RK4_STABLE:
            need = int(np.ceil(nu * problem.final_time / int(self.intervals) / RK4_STABLE))
            raise ValueError(f"single-shooting: the RK4 step t_f / (K substeps) = {dt:.3g} with friction {nu:g} is unstable (friction x step must be "
                             f"<= {RK4_STABLE}); use substeps >= {need} or more intervals")
        if solver is not None:
            check_ipopt_options(solver.options)


def _compiled(fun: ca.Function, wanted: bool) -> ca.Function:
    if not wanted:
        return fun
    if not jit_available():
        warnings.warn("single-shooting: no C compiler (gcc/cc) on the PATH: evaluating in CasADi's virtual machine (slower)", RuntimeWarning, stacklevel=3)
        return fun
    try:
        return compile_function(fun, ("-O2",))
    except (OSError, RuntimeError, subprocess.CalledProcessError) as exc:
        warnings.warn(f"single-shooting: compiling the gradient failed ({exc}); evaluating in CasADi's virtual machine", RuntimeWarning, stacklevel=3)
        return fun


def _projected_gradient(U, grad, lower, upper) -> float:
    """The first-order optimality error of a box-constrained problem, unscaled: ``max |P(U - grad) - U|`` (0 at a KKT point)."""
    return float(np.max(np.abs(np.clip(U - grad, lower, upper) - U))) if U.size else 0.0


class _Objective:
    """J(U) and its gradient for IPOPT, from one compiled reverse sweep: both are computed at once and
    kept for the last U, since IPOPT asks for f and grad_f at the same point one after the other."""

    def __init__(self, value_grad: ca.Function, shape: tuple[int, int]):
        self.value_grad, self.shape, self.last, self.evaluations = value_grad, shape, None, 0

    def at(self, u: np.ndarray):
        u = np.asarray(u, float).ravel()
        if self.last is None or not np.array_equal(self.last[0], u):
            J, g = self.value_grad(u.reshape(self.shape, order="F"))
            self.last = (u.copy(), float(J), np.asarray(g).ravel(order="F"))
            self.evaluations += 1
        return self.last[1], self.last[2]


class _Value(ca.Callback):
    """J as a CasADi function of the stacked controls; its Jacobian (the gradient) is :class:`_Gradient`."""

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
        return [self.objective.at(arg[0])[0]]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self.gradient = _Gradient(self.objective, self.n, name, opts)  # kept alive with the objective
        return self.gradient


class _Gradient(ca.Callback):
    """The Jacobian of :class:`_Value` (inputs: U and J's nominal value; output: the 1 x n gradient)."""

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


def solve_single_shooting(problem, method: SingleShooting, warm_start, solver, seconds: dict | None = None, progress=None):
    """Solve ``problem`` in the reduced space of its controls by IPOPT (limited-memory Hessian), from ``warm_start``; verify as every solve.

    The only constraints are the controls' bounds; ``solver``'s ``max_iter``, ``tol`` and IPOPT
    ``options`` apply as to any solve (its ``hessian`` is always limited-memory here: an exact reduced
    Hessian costs about five gradients per direction, docs/large-herds.md).
    """
    method.check(problem, solver)
    report = progress or (lambda event, **info: None)
    seconds = dict(seconds or {})
    model = problem.model
    M, K = model.n_drivers, int(method.intervals)

    report("phase", name="build")
    t0 = time.perf_counter()
    roll = Rollout(problem, K, method.substeps, method.grading(problem))
    value_grad = _compiled(ca.Function("gbr_reduced", [roll.U], [roll.total, ca.gradient(roll.total, roll.U)], ["U"], ["J", "grad"]), method.compiled)
    outputs = ca.Function("gbr_reduced_states", [roll.U], [roll.states, roll.terms], ["U"], ["states", "terms"])
    lower = np.concatenate([np.full((M, K), problem.controls.pursuit[0]), np.full((M, K), problem.controls.circumvention[0])]).ravel(order="F")
    upper = np.concatenate([np.full((M, K), problem.controls.pursuit[1]), np.full((M, K), problem.controls.circumvention[1])]).ravel(order="F")
    objective = _Objective(value_grad, (2 * M, K))
    n = lower.size
    U = ca.MX.sym("U", n)
    value = _Value(objective, n)
    opts = solver.own_options() | {"ipopt.hessian_approximation": "limited-memory", "ipopt.limited_memory_max_history": int(method.memory),
                                   "expand": False}
    if progress is not None:
        opts["iteration_callback"] = _Iterations(n, 0, progress)
    nlp = ca.nlpsol("gbr_single_shooting", "ipopt", {"x": U, "f": value(U)}, opts)
    seconds["build"] = time.perf_counter() - t0

    report("phase", name="warm start")
    t0 = time.perf_counter()
    warm_start = warm_start.resolve(problem)
    tf0, schedule = warm_start.initial(problem)
    grid = method.state_times(problem.final_time)
    kp0, kc0 = grid_averages(schedule, model, problem.x0, grid)
    u0 = np.vstack([kp0, kc0]).ravel(order="F")
    seconds["warm_start"] = time.perf_counter() - t0

    report("phase", name="solve")
    t_solve = time.perf_counter()
    result = nlp(x0=u0, lbx=lower, ubx=upper)
    stats = nlp.stats()
    seconds["solve"] = time.perf_counter() - t_solve
    u = np.asarray(result["x"], float).ravel()
    status = str(stats.get("return_status", "unknown"))
    error = _projected_gradient(u, objective.at(u)[1], lower, upper)  # IPOPT's own measure is scaled; this one is not

    U_opt = u.reshape(2 * M, K, order="F")
    X, T = outputs(U_opt)
    T = np.asarray(T).ravel()
    names = TERM_NAMES["stabilization"]
    terms = {"total": float(T[0] + T[1] + T[2])} | {name: float(v) for name, v in zip(names[:3], T[:3])}
    kp, kc = U_opt[:M].T, U_opt[M:].T
    sol = Solution(
        problem=problem, method=method, times=grid, states=np.asarray(X).T.copy(),
        kappa_p=np.vstack([kp, kp[-1:]]), kappa_c=np.vstack([kc, kc[-1:]]), final_time=float(grid[-1]),
        cost=terms, running_unweighted=float(T[3]), status=status, iterations=int(stats.get("iter_count", 0)), seconds=seconds,
        warnings=[], warm_start=warm_start.describe() | {"final_time_used": float(grid[-1])},
        raw={"w": u, "lam_g": np.zeros(0), "lam_x": np.asarray(result["lam_x"], float).ravel(), "n_variables": int(n), "n_constraints": 0,
             "optimality_error": error, "timing": {"evaluations": float(objective.evaluations), "seconds_per_evaluation": seconds["solve"] / max(1, objective.evaluations)},
             "solver": solver.describe() | {"hessian": "limited-memory", "limited_memory_max_history": int(method.memory)}},
    )
    seconds["solve"] = time.perf_counter() - t_solve  # the rollout of the optimum included, as the phase display counts it
    report("phase", name="verification")
    return finish(sol, solver, seconds)

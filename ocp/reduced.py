"""Reduced-space (single-shooting) building blocks: the states as a function of the controls.

A fixed-horizon problem (stabilisation) has only box constraints on its controls, and a guidance
problem only those and the bounds of its free final time, so their true unknowns are the ``2 M K``
control values (and t_f); the states of all ``M + N`` agents follow from them by integration.  This
module writes that map in CasADi so that it stays cheap for herds (:class:`Rollout`, the reference
that :mod:`ocp.adjoint`'s compiled evaluator is tested against, and its fallback):

* the pairwise forces as ``N x N`` (and ``M x N``, ``M x M``) matrix operations on MX
  (one matrix node per operation instead of one scalar node per pair: five times cheaper
  to evaluate than the model's straight-line SX at 4 x 64, and small enough to compile);
* one RK4 interval (``substeps`` steps, the same scheme and graded first interval as
  :class:`ocp.methods.MultipleShooting`, so the discrete problems are the same) as a
  function, rolled over the intervals by ``mapaccum``;
* the stabilisation cost's quadrature by the same RK4 stages; guidance's terminal miss and price of time.

:class:`SingleShooting` is the solve mode built on it (``[method] transcription = "single-shooting"``):
the controls (and t_f) are the only unknowns, the objective and its gradient come from the C discrete
adjoint of :mod:`ocp.adjoint` (or CasADi's reverse mode through :class:`Rollout`), and the
bound-constrained problem is solved by IPOPT with a limited-memory (L-BFGS) Hessian from the warm
start's controls, the objective and gradient handed to it through a callback.  The discretisation is
chosen by an error estimate (:func:`discretisation`).  Why this route and not another:
docs/large-herds.md has each route's measured cost per iteration, iterations and J.

Nothing here is compiled or evaluated at import.
"""

from __future__ import annotations

import subprocess
import time
import warnings
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from models.rk4 import rk4_step

from . import adjoint, blas
from .derivatives import compile_function, jit_available
from .engine import _Iterations, finish
from .options import VERIFY_TOLERANCE, check_ipopt_options, nlpsol_options
from .methods import TERM_NAMES, MultipleShooting, _evader_mean_square, _horizon_length, stage_cost_function
from .problem import GuidanceProblem, StabilizationProblem
from .solution import ACCEPTABLE_STATUS, SUCCESS_STATUSES, Solution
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
    """``(x, [kappa_p; kappa_c; h]) -> (x_next, terms)``: one interval of ``substeps`` RK4 steps (MX).

    The scheme of :class:`ocp.methods.MultipleShooting` (:func:`models.rk4.rk4_step`, a stabilisation's cost
    by the same stages); ``terms`` are the interval's cost terms (``ocp.methods.TERM_NAMES[problem.kind]``;
    a guidance problem's interval has only its running cost).
    """
    model = problem.model
    M = model.n_drivers
    stabilization = isinstance(problem, StabilizationProblem)
    f = pair_rhs(model)
    l = stage_cost_function(problem) if stabilization else None
    x, u = ca.MX.sym("x", model.n_states), ca.MX.sym("u", 2 * M + 1)
    kp, kc, h = u[:M], u[M : 2 * M], u[2 * M]
    dt = h / int(substeps)
    xk, q = x, 0
    for _ in range(int(substeps)):
        if stabilization:
            xk, dq = rk4_step(f, xk, kp, kc, dt, quadrature=l)
            q = q + dq
        else:
            xk = rk4_step(f, xk, kp, kc, dt)
    kc2 = ca.sumsqr(kc) / M
    if stabilization:
        terms = ca.vertcat(q[0], q[1], problem.running_weight * h * kc2, h * kc2)
    else:
        terms = ca.vertcat(0, problem.running_weight * h * kc2, 0, h * kc2)
    return ca.Function("interval", [x, u], [xk, terms], ["x", "u"], ["x_next", "terms"])


class Rollout:
    """The states and cost of a stabilisation or guidance problem as functions of its controls (and a guidance problem's t_f).

    Columns are the integration pieces: the ``g + 1`` graded pieces of the first interval (one
    control value, lengths ``h ocp.methods.start_fractions(g)``), then intervals 1 .. K-1; ``h = t_f / K``.

    Attributes
    ----------
    U : MX (2 M, K), the controls (kappa_p rows, then kappa_c rows)
    tf : MX scalar (guidance: the free final time) or None (stabilisation: the problem's fixed horizon)
    states : MX (n_x, K + 1), the states at the nodes
    terms : MX (4,), the cost terms summed over the horizon (``ocp.methods.TERM_NAMES[problem.kind]``)
    total : MX, J
    """

    def __init__(self, problem, intervals: int, substeps: int, grading: int):
        model = problem.model
        M, K, g = model.n_drivers, int(intervals), int(grading)
        guidance = isinstance(problem, GuidanceProblem)
        self.tf = ca.MX.sym("t_f") if guidance else None
        h = (self.tf if guidance else problem.final_time) / K
        step = interval_step(problem, substeps)
        fractions, control = adjoint.pieces(K, g)
        self.U = ca.MX.sym("U", 2 * M, K)
        cols = ca.vertcat(self.U[:, control.tolist()], h * ca.DM(fractions).T)
        X, T = step.mapaccum("rollout", len(control))(ca.DM(problem.x0), cols)
        self.states = ca.horzcat(ca.DM(problem.x0), X[:, list(range(g, g + K))])  # column g + k - 1 ends interval k - 1
        self.terms = ca.sum2(T)
        if guidance:  # the terminal miss and the price of time
            terminal = _evader_mean_square(model, self.states[:, K], ca.DM(problem.target))
            self.terms = self.terms + ca.vertcat(terminal, 0, problem.delta_time * self.tf, 0)
        self.total = self.terms[0] + self.terms[1] + self.terms[2]
        self.grading, self.intervals, self.substeps = g, K, int(substeps)


# The L-BFGS memory (pairs of steps kept; IPOPT's limited_memory_max_history).  Measured with scipy's
# L-BFGS-B from the barycenter's controls on Figure 14's set-up at 4 x 4: the default 10 took 245
# iterations, 50 took 142, 200 took 131 (docs/large-herds.md).
LBFGS_MEMORY = 200

# RK4's stability interval on the negative real axis (|1 + z + z^2/2 + z^3/6 + z^4/24| <= 1 for -2.785 <= z <= 0).
RK4_STABLE = 2.78

# RK4 steps per interval for a herd in the reduced space: with 4, RK4's error amplified by an unstable end phase
# left the 4 x 64 herd's optimum unverified; with 8 both its local optima verify (docs/large-herds.md).  The other
# transcriptions keep their own defaults; :func:`discretisation` refines further where its estimate asks.
HERD_SUBSTEPS = 8

# The discretisation error that :func:`discretisation` accepts, as a fraction of the verification tolerance
# (ocp.options.VERIFY_TOLERANCE).  Before the solve, on the warm start's controls: room for the optimum's
# trajectory to amplify the error more.  After it, on the optimum's own: room only for the estimate's error
# against the drift the verification then measures (docs/large-herds.md compares them); a re-solve costs
# about as many iterations as the solve, so it is not spent on an optimum that verifies.
REFINE_FRACTION = 0.25
OPTIMUM_FRACTION = 0.5
# The finest discretisation the refinement goes to: 64 substeps, 30 halvings of the first interval.
MAX_SUBSTEPS = 64
MAX_GRADING = 30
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


@dataclass(frozen=True)
class SingleShooting:
    """Reduced space (single shooting): only the controls (and a guidance problem's t_f) are unknowns.

    The states are the RK4 rollout of the controls (:class:`Rollout`, the scheme of
    :class:`ocp.methods.MultipleShooting` with the same ``substeps`` and graded first interval, so
    both reach the same discrete optimum).  For herds: the unknowns stay ``2 M K`` whatever N is,
    and one gradient costs a few rollouts, ``O(K N^2)``, where collocation factorises dense
    ``(d n_x)^2`` blocks per interval.  Stabilisation (a fixed horizon) and guidance (t_f free within
    its bounds, or fixed); not waypoints (their phases' ends are more than box constraints).

    Parameters
    ----------
    intervals : int
        K, control intervals (piecewise-constant controls).
    substeps : int
        RK4 steps per interval (:data:`HERD_SUBSTEPS` unless given); with ``refine`` the least used.
    start_grading : int or None
        Halvings of the first interval (None: as :meth:`ocp.methods.MultipleShooting.grading`); with ``refine`` the least used.
    memory : int
        The L-BFGS memory (:data:`LBFGS_MEMORY`, IPOPT's ``limited_memory_max_history``).
    compiled : bool
        Use the system C compiler at all: False evaluates in CasADi's virtual machine (slow; for checking).
    evaluator : {"compiled", "casadi"}
        "compiled" (default): the objective and its gradient by the C discrete adjoint of :mod:`ocp.adjoint`,
        built once per kernel set and cached (CasADi's path, with one warning, where it cannot be built);
        "casadi": CasADi's reverse mode through :class:`Rollout`, generated as C and compiled (-O2).
    refine : bool
        Before the solve, refine the first interval's grading and then the substeps until the discretisation
        error of the warm start's rollout is below :data:`REFINE_FRACTION` of the verification tolerance
        (:func:`discretisation`).  The solution's ``method`` has the values used.
    """

    intervals: int = 100
    substeps: int = HERD_SUBSTEPS
    start_grading: int | None = None
    memory: int = LBFGS_MEMORY
    compiled: bool = True
    evaluator: str = "compiled"
    refine: bool = True

    name = "single-shooting"

    def __post_init__(self):
        self.shooting()  # the discretisation's own checks (intervals, substeps, start_grading)
        if int(self.memory) < 1:
            raise ValueError(f"memory = {self.memory} must be >= 1 (L-BFGS pairs)")
        if self.evaluator not in adjoint.EVALUATORS:
            raise ValueError(f"evaluator = {self.evaluator!r}: use \"compiled\" (the C discrete adjoint) or \"casadi\" (CasADi's reverse mode)")

    def describe(self) -> dict:
        out = {"transcription": self.name, "intervals": int(self.intervals), "substeps": int(self.substeps), "memory": int(self.memory),
               "evaluator": self.evaluator if self.compiled else "casadi (virtual machine)", "refine": bool(self.refine)}
        if self.start_grading is not None:
            out["start_grading"] = int(self.start_grading)
        return out

    def with_intervals(self, intervals: int) -> "SingleShooting":
        return replace(self, intervals=int(intervals))

    def shooting(self) -> MultipleShooting:
        """The multiple-shooting transcription of the same discretisation."""
        return MultipleShooting(int(self.intervals), int(self.substeps), "rk4", self.start_grading)

    def grading(self, problem) -> int:
        return self.shooting().grading(problem)

    def state_times(self, final_time: float) -> np.ndarray:
        return np.linspace(0.0, final_time, int(self.intervals) + 1)

    def check(self, problem, solver=None) -> None:
        """Refuse a problem this mode cannot solve, or IPOPT options it would ignore (one line, before anything is built)."""
        if not isinstance(problem, (StabilizationProblem, GuidanceProblem)):
            raise ValueError(f"transcription single-shooting solves stabilisation and guidance problems; this is a {problem.kind} problem: "
                             "use collocation or multiple-shooting")
        # RK4 is stable on the friction modes (rate nu) only for nu dt <= 2.78: beyond, the rollout blows up
        # (J ~ 1e165 from any start) and no optimizer can repair it.  A free t_f: its upper bound, the longest steps.
        nu = max(problem.model.driver_friction + problem.model.evader_friction)
        tf = problem.final_time if isinstance(problem, StabilizationProblem) else _horizon_length(problem)
        dt = tf / int(self.intervals) / int(self.substeps)
        if nu * dt > RK4_STABLE:
            need = int(np.ceil(nu * tf / int(self.intervals) / RK4_STABLE))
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
        if method.refine and status in SUCCESS_STATUSES:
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
    notes = []
    if status == ACCEPTABLE_STATUS:
        notes.append("IPOPT stopped at an acceptable level, not at the requested tolerance (Solved_To_Acceptable_Level)")
        warnings.warn(notes[-1], RuntimeWarning, stacklevel=2)
    evaluations, gradients = sum(r["evaluations"] for r in runs), sum(r["gradients"] for r in runs)
    sol = Solution(
        problem=problem, method=used, times=times, states=X, kappa_p=np.vstack([kp, kp[-1:]]), kappa_c=np.vstack([kc, kc[-1:]]),
        final_time=float(times[-1]), cost=terms, running_unweighted=float(T[3]), status=status, iterations=iterations,
        seconds=seconds, warnings=notes, warm_start=warm_start.describe() | {"final_time_used": float(grid[-1])},
        raw={"w": w, "lam_g": np.zeros(0), "lam_x": np.asarray(result["lam_x"], float).ravel(), "n_variables": int(n), "n_constraints": 0,
             "optimality_error": error, "discretisation": record | {"substeps": int(substeps), "start_grading": int(grading), "solves": runs},
             "timing": {"evaluations": float(evaluations), "gradients": float(gradients),
                        "seconds_per_evaluation": seconds["solve"] / max(1, evaluations), "evaluator": ev.kind},
             "solver": solver.describe() | {"hessian": "limited-memory", "limited_memory_max_history": int(method.memory), "ipopt_defaults": dict(added),
                                            "blas": blas.status()["active"]}},
    )
    seconds["solve"] += time.perf_counter() - t_solve  # the rollout of the optimum included, as the phase display counts it
    report("phase", name="verification")
    return finish(sol, solver, seconds)

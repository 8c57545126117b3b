"""The reduced space's states as a CasADi function of the controls: the herd's dynamics written for large herds.

* the pairwise forces as ``N x N`` (and ``M x N``, ``M x M``) matrix operations on MX (:func:`pair_rhs`: one
  matrix node per operation instead of one scalar node per pair, so that it stays cheap to evaluate and small
  enough to compile);
* one RK4 interval (``substeps`` steps, the scheme and graded first interval of
  :class:`ocp.methods.MultipleShooting`, so that the discrete problems are the same) as a function
  (:func:`interval_step`), rolled over the intervals by ``mapaccum`` (:class:`Rollout`);
* the stabilisation cost's quadrature by the same RK4 stages; guidance's terminal miss and price of time.

:class:`Rollout` is the reference that :mod:`ocp.adjoint`'s compiled evaluator is tested against, and its
fallback; :mod:`ocp.reduced` solves on either.  Nothing here is compiled or evaluated at import.
"""

from __future__ import annotations

import subprocess
import warnings

import casadi as ca
import numpy as np

from models.rk4 import rk4_step

from .costs import stage_cost_function
from .transcription.grading import start_fractions
from .derivatives import compile_function, jit_available
from .view import View

__all__ = ["pair_rhs", "inverse_square_polynomial", "interval_step", "pieces", "Rollout", "compiled"]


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
    if model.driver_repulsion != "mean":  # the compiled adjoint shares the 1/M of f_e: one rule for both evaluators
        raise ValueError(f"the reduced space's dynamics divide the driver-driver repulsion by M (driver_repulsion = \"mean\"), "
                         f"not {model.driver_repulsion!r}: use collocation or multiple-shooting")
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
    by the same stages); ``terms`` are the interval's cost terms (``ocp.costs.TERM_NAMES[problem.kind]``;
    a guidance problem's interval has only its running cost).
    """
    model = problem.model
    M = model.n_drivers
    stabilization = problem.kind == "stabilization"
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
    control value, lengths ``h ocp.transcription.grading.start_fractions(g)``), then intervals 1 .. K-1; ``h = t_f / K``.

    Attributes
    ----------
    U : MX (2 M, K), the controls (kappa_p rows, then kappa_c rows)
    tf : MX scalar (guidance: the free final time) or None (stabilisation: the problem's fixed horizon)
    states : MX (n_x, K + 1), the states at the nodes
    terms : MX (4,), the cost terms summed over the horizon (``ocp.costs.TERM_NAMES[problem.kind]``)
    total : MX, J
    """

    def __init__(self, problem, intervals: int, substeps: int, grading: int):
        model = problem.model
        M, K, g = model.n_drivers, int(intervals), int(grading)
        guidance = problem.kind == "guidance"
        self.tf = ca.MX.sym("t_f") if guidance else None
        h = (self.tf if guidance else problem.final_time) / K
        step = interval_step(problem, substeps)
        fractions, control = pieces(K, g)
        self.U = ca.MX.sym("U", 2 * M, K)
        cols = ca.vertcat(self.U[:, control.tolist()], h * ca.DM(fractions).T)
        X, T = step.mapaccum("rollout", len(control))(ca.DM(problem.x0), cols)
        self.states = ca.horzcat(ca.DM(problem.x0), X[:, list(range(g, g + K))])  # column g + k - 1 ends interval k - 1
        self.terms = ca.sum2(T)
        if guidance:  # the terminal miss and the price of time
            final = View(model, self.states[:, K])
            terminal = final.mean_square_distance(final.evader_positions, ca.DM(problem.target))
            self.terms = self.terms + ca.vertcat(terminal, 0, problem.delta_time * self.tf, 0)
        self.total = self.terms[0] + self.terms[1] + self.terms[2]
        self.grading, self.intervals, self.substeps = g, K, int(substeps)


def compiled(fun: ca.Function, wanted: bool) -> ca.Function:
    """``fun`` compiled by the system C compiler (-O2) when ``wanted`` and possible; else ``fun`` as it is, with one warning."""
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


def pieces(intervals: int, grading: int):
    """Per integration piece of the rollout: its length as a fraction of h and its control interval.

    The ``g + 1`` graded pieces of the first interval (:func:`ocp.transcription.grading.start_fractions`, one control value), then
    intervals 1 .. K-1: the columns of :class:`Rollout` and the pieces of the compiled evaluator."""
    g, K = int(grading), int(intervals)
    return np.concatenate([start_fractions(g), np.ones(K - 1)]), np.concatenate([np.zeros(g + 1, dtype=np.int64), np.arange(1, K)])


"""The reduced space's states as a CasADi function of the controls: the herd's dynamics written for large herds.

* the pairwise forces as matrix operations on MX (:func:`ocp.pairs.pair_rhs`);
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
from .pairs import pair_rhs
from .transcription.grading import start_fractions
from .derivatives import compile_function, jit_available
from .view import View

__all__ = ["interval_step", "pieces", "Rollout", "compiled"]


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


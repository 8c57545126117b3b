"""Multiple shooting: states at the K + 1 nodes, each interval integrated by ``substeps`` RK4 steps.

The cost's running terms are integrated by the same RK4 stages (:func:`models.rk4.rk4_step`'s
quadrature of the pricing's integrand, :mod:`ocp.costs`).  ``integrator = "cvodes"`` integrates each
interval adaptively instead (slower; for checking), its cost by CVODES quadratures.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.rk4 import rk4_step

from ..costs import pricing
from ..variables import VariableBlocks
from .grading import element_layout, start_fractions
from .nlp import Stage, Transcription, assemble, column_times, control_blocks, end_stage, interval_rows, joined, phases, positions, time_inputs

__all__ = ["interval_function", "stage_function", "constraint_points", "transcribe"]


def interval_function(method, problem) -> ca.Function:
    """``(x, kappa_p, kappa_c, h) -> (x_next, q, g)`` over one interval; ``q`` the integral of each cost term's integrand,
    ``g`` the hard path constraints at the end of every RK4 substep (:mod:`ocp.constraints`; empty without them)."""
    model = problem.model
    f = model.function()
    l = pricing(problem).integrand
    path = interval_rows(problem)
    x, kp, kc = model.symbols()
    h = ca.SX.sym("h")
    if method.integrator == "cvodes":
        # Cost quadrature by CVODES too, so the two integrators see the same problem.
        tau_h = ca.SX.sym("h")
        dae = {"x": x, "p": ca.vertcat(kp, kc, tau_h), "ode": tau_h * f(x, kp, kc), "quad": tau_h * l(x, kp, kc)}
        integ = ca.integrator("interval", "cvodes", dae, 0.0, 1.0, {"reltol": 1e-10, "abstol": 1e-10})
        xm, km, cm, hm = ca.MX.sym("x", x.shape), ca.MX.sym("kp", kp.shape), ca.MX.sym("kc", kc.shape), ca.MX.sym("h")
        out = integ(x0=xm, p=ca.vertcat(km, cm, hm))
        g = ca.MX(0, 1) if path is None else path.fun(out["xf"], km, cm)  # at the interval's end: CVODES has no substeps
        return ca.Function("interval", [xm, km, cm, hm], [out["xf"], out["qf"], g], ["x", "kappa_p", "kappa_c", "h"], ["x_next", "q", "g"])
    m = int(method.substeps)
    dt = h / m
    xk, q, g = x, 0, []
    for _ in range(m):
        xk, dq = rk4_step(f, xk, kp, kc, dt, quadrature=lambda xs: l(xs, kp, kc))
        q = q + dq
        if path is not None:
            g.append(path.fun(xk, kp, kc))
    return ca.Function("interval", [x, kp, kc, h], [xk, q, ca.vertcat(*g) if g else ca.SX(0, 1)], ["x", "kappa_p", "kappa_c", "h"],
                       ["x_next", "q", "g"])


def constraint_points(method) -> int:
    """Path-constraint points per interval: the end of every RK4 substep (CVODES: the interval's end)."""
    return 1 if method.integrator == "cvodes" else int(method.substeps)


def stage_function(method, problem) -> ca.Function:
    """One interval (or one piece of a graded first interval) as a stage.

    ``(v, c) -> (x_next - x_{k+1}, terms)`` with ``v = [x_k, x_{k+1}, kappa_p, kappa_c, t_f]`` and ``c`` the
    piece's length as a fraction of ``h = t_f / K`` (1 for a whole interval); for a waypoints problem
    ``t_f`` is the duration T_p of the interval's phase.
    """
    model = problem.model
    nx, M, K = model.n_states, model.n_drivers, int(method.intervals)
    step = interval_function(method, problem)
    SYM = ca.MX if method.integrator == "cvodes" else ca.SX
    v, c = SYM.sym("v", 2 * nx + 2 * M + 1), SYM.sym("c", 1)
    x, x_next = v[:nx], v[nx : 2 * nx]
    kp, kc, tf = v[2 * nx : 2 * nx + M], v[2 * nx + M : 2 * nx + 2 * M], v[-1]
    h = c * tf / K
    xe, q, g = step(x, kp, kc, h)
    return ca.Function("interval", [v, c], [ca.vertcat(xe - x_next, g), q], ["v", "c"], ["r", "terms"])


def transcribe(method, problem) -> Transcription:
    K, nx = int(method.intervals), problem.model.n_states
    n_int = phases(problem) * K
    g = method.grading(problem)
    v = VariableBlocks()
    v.add("X", (nx, n_int + 1))
    v.blocks["X"].lower[:, 0] = problem.x0
    v.blocks["X"].upper[:, 0] = problem.x0
    if g > 0:
        v.add("X_start", (nx, g))  # states between the pieces of the graded first interval
    control_blocks(problem, v, K)
    pos = positions(v)
    starts, ends, control, fraction = element_layout(pos, n_int, g)
    inputs = np.vstack([starts, ends, pos["kappa_p"][:, control], pos["kappa_c"][:, control], time_inputs(problem, pos, control, K)])
    path = interval_rows(problem)
    piece_starts = np.cumsum(start_fractions(g))[:-1]
    column_starts = np.concatenate([[0.0], piece_starts, np.arange(1, n_int)])
    stages = [Stage("interval", stage_function(method, problem), inputs, fraction[None, :], n_equalities=None if path is None else nx,
                    constraints=path, points=constraint_points(method), times=column_times(problem, method, column_starts),
                    intervals=control)]
    stages.extend(end_stage(problem, pos, K))

    def fill(states_at, grids):
        out = {"X": states_at(joined(grids)).T}
        if g > 0:
            out["X_start"] = states_at((grids[0][1] - grids[0][0]) * piece_starts).T
        return out

    tr = assemble(problem, method, v, stages, fill)
    tr.point_spacing = 1.0 / constraint_points(method)
    tr.start_grading = g
    tr.extra_times = (lambda final_time: final_time / K * piece_starts) if g > 0 else None
    return tr

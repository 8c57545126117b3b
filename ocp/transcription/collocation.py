"""Direct collocation: a degree-d polynomial per interval through d collocation points (Radau IIA or Gauss--Legendre).

The second-order form (the default) keeps only the velocities as variables at the collocation points: the
model is ``position' = velocity``, so the positions there are the integral of the velocity polynomial
(:func:`collocation_positions`).  The cost's running terms are integrated by the collocation quadrature
(weights B) of the pricing's integrand (:mod:`ocp.costs`).  Which scheme to pick: :class:`ocp.methods.DirectCollocation`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..costs import pricing
from ..variables import VariableBlocks
from .grading import element_layout, start_fractions
from .nlp import Stage, Transcription, assemble, column_times, control_blocks, end_stage, interval_rows, joined, phases, positions, time_inputs

__all__ = ["collocation_points", "coefficients", "second_order_split", "state_times", "interval_function", "collocation_positions",
           "stage_function", "stage_lift", "constraint_points", "transcribe"]


def collocation_points(degree: int, scheme: str) -> np.ndarray:
    return np.asarray(ca.collocation_points(degree, scheme))


def second_order_split(model):
    """Position and velocity rows of the state; checks that the model is ``position' = velocity``."""
    pos, vel = model.layout.position_rows(), model.layout.velocity_rows()
    f = model.function()
    rng = np.random.default_rng(1)
    for _ in range(3):
        x = rng.normal(size=model.n_states)
        xdot = np.asarray(f(x, rng.uniform(size=model.n_drivers), rng.normal(size=model.n_drivers))).ravel()
        if not np.allclose(xdot[pos], x[vel], rtol=0, atol=1e-12):
            raise ValueError("form='second-order' needs a model whose position rows are its velocities; use form='first-order'")
    return pos, vel


def coefficients(method):
    """Collocation points tau (d,), derivative matrix C (d+1, d), end weights D (d+1,), quadrature B (d+1,)."""
    d = int(method.degree)
    tau = np.append(0.0, collocation_points(d, method.scheme))
    C = np.zeros((d + 1, d + 1))
    D = np.zeros(d + 1)
    B = np.zeros(d + 1)
    for j in range(d + 1):
        p = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = p(1.0)
        dp = np.polyder(p)
        for r in range(d + 1):
            C[j, r] = dp(tau[r])
        B[j] = np.polyint(p)(1.0)
    return tau, C, D, B

def state_times(method, final_time: float) -> np.ndarray:
    K = int(method.intervals)
    tau = coefficients(method)[0]
    h = final_time / K
    return np.concatenate([k * h + h * tau for k in range(K)] + [[final_time]])

def constraint_points(method) -> int:
    """Path-constraint points per interval: the d collocation points (Radau's last is the interval's end), and the end
    where it is not one of them (Gauss--Legendre)."""
    return int(method.degree) + (0 if method.scheme == "radau" else 1)


def _path_rows(method, problem, points, x_end, kp, kc):
    """The hard path constraints at the collocation points (and the end for Gauss--Legendre), stacked."""
    path = interval_rows(problem)
    if path is None:
        return ca.SX(0, 1)
    if method.scheme != "radau":
        points = list(points) + [x_end]
    return ca.vertcat(*[path.fun(xj, kp, kc) for xj in points])


def interval_function(method, problem) -> ca.Function:
    """``(x, Z, kappa_p, kappa_c, h) -> (defects, x_end, q, g)`` on one interval: ``q`` the quadrature of each cost term,
    ``g`` the hard path constraints at its constraint points (:func:`constraint_points`; empty without them).

    ``Z`` is (n_x, d) for the first-order form, (n_x / 2, d) velocities for the second-order form.
    """
    model = problem.model
    f = model.function()
    l = pricing(problem).integrand
    d, nx = int(method.degree), model.n_states
    tau, C, D, B = coefficients(method)
    x, kp, kc = model.symbols()
    h = ca.SX.sym("h")
    if method.form == "second-order":
        Z = ca.SX.sym("Z", nx // 2, d)
        P = collocation_positions(method, model, x, Z, h)
        defects, x_end, q, g = second_order_interval(method, problem, x, Z, kp, kc, h, P)
    else:
        Z = ca.SX.sym("Z", nx, d)
        pts = [x] + [Z[:, j] for j in range(d)]
        defects, q = [], 0
        for j in range(1, d + 1):
            slope = sum(C[r, j] * pts[r] for r in range(d + 1))
            defects.append(slope - h * f(pts[j], kp, kc))
            q = q + B[j] * h * l(pts[j], kp, kc)
        x_end = sum(D[r] * pts[r] for r in range(d + 1))
        defects = ca.vertcat(*defects)
        g = _path_rows(method, problem, pts[1:], x_end, kp, kc)
    return ca.Function(
        "interval", [x, Z, kp, kc, h], [defects, x_end, q, g], ["x", "Z", "kappa_p", "kappa_c", "h"], ["defects", "x_end", "q", "g"]
    )

def collocation_positions(method, model, x, Z, h):
    """Second-order form: positions at the d collocation points, ``(n_x / 2, d)``.

    Velocities V_j at the collocation points are the variables; the position polynomial
    through p_k with these slopes gives P_j = p_k + h (A V)_j, A = inverse of C[1:, 1:]^T.
    (Positions as the variables give the same solution, but their velocities (C P)/h make
    the KKT system badly scaled on short elements.)
    """
    d = int(method.degree)
    C = coefficients(method)[1]
    pos, _ = second_order_split(model)
    A = np.linalg.inv(C[1:, 1:].T)
    p = x[pos.tolist()]
    return ca.horzcat(*[p + h * sum(A[j, r] * Z[:, r] for r in range(d)) for j in range(d)])

def second_order_interval(method, problem, x, Z, kp, kc, h, P):
    """Defects, end state, quadrature and path constraints of one interval, given the positions ``P`` at its collocation points."""
    model = problem.model
    f, l = model.function(), pricing(problem).integrand
    d, nx = int(method.degree), model.n_states
    _, C, D, B = coefficients(method)
    pos, vel = second_order_split(model)
    pos_l, vel_l = pos.tolist(), vel.tolist()
    pv = [x[vel_l]] + [Z[:, j] for j in range(d)]
    pp = [x[pos_l]] + [P[:, j] for j in range(d)]
    defects, q, points = [], 0, []
    for j in range(1, d + 1):
        xj = ca.SX.zeros(nx)
        xj[pos_l], xj[vel_l] = pp[j], pv[j]
        defects.append(sum(C[r, j] * pv[r] for r in range(d + 1)) - h * f(xj, kp, kc)[vel_l])
        q = q + B[j] * h * l(xj, kp, kc)
        points.append(xj)
    x_end = ca.SX.zeros(nx)
    x_end[pos_l] = sum(D[r] * pp[r] for r in range(d + 1))
    x_end[vel_l] = sum(D[r] * pv[r] for r in range(d + 1))
    return ca.vertcat(*defects), x_end, q, _path_rows(method, problem, points, x_end, kp, kc)


def stage_function(method, problem) -> ca.Function:
    """One interval (or one element of a graded first interval) as a stage.

    ``(v, c) -> ([defects; x_end - x_{k+1}], terms)`` with ``v = [x_k, vec(Z_k), x_{k+1}, kappa_p, kappa_c, t_f]``
    and ``c`` the element's length as a fraction of ``h = t_f / K`` (1 for a whole interval); for a
    waypoints problem ``t_f`` is the duration T_p of the interval's phase.
    """
    v, c, parts = _stage_parts(method, problem)
    defects, x_end, q, g = interval_function(method, problem)(parts["x"], parts["Z"], parts["kp"], parts["kc"], parts["h"])
    return ca.Function("interval", [v, c], list(_stage_outputs(parts, defects, x_end, q, g)), ["v", "c"], ["r", "terms"])


def stage_lift(method, problem):
    """Second-order form: the stage as ``(inner, aux)`` (see :class:`ocp.transcription.nlp.Stage`), the collocation positions lifted out."""
    v, c, parts = _stage_parts(method, problem)
    aux = ca.Function("positions", [v, c], [ca.vec(collocation_positions(method, problem.model, parts["x"], parts["Z"], parts["h"]))], ["v", "c"], ["P"])
    P = ca.SX.sym("P", aux.size1_out(0))
    Pm = ca.reshape(P, problem.model.n_states // 2, int(method.degree))
    defects, x_end, q, g = second_order_interval(method, problem, parts["x"], parts["Z"], parts["kp"], parts["kc"], parts["h"], Pm)
    inner = ca.Function("interval_lifted", [v, P, c], list(_stage_outputs(parts, defects, x_end, q, g)), ["v", "P", "c"], ["r", "terms"])
    return inner, aux


def _stage_parts(method, problem):
    model = problem.model
    nx, M, K, d = model.n_states, model.n_drivers, int(method.intervals), int(method.degree)
    rows = nx // 2 if method.form == "second-order" else nx
    nz = rows * d
    v, c = ca.SX.sym("v", 2 * nx + nz + 2 * M + 1), ca.SX.sym("c", 1)
    o = 2 * nx + nz
    parts = {"x": v[:nx], "Z": ca.reshape(v[nx : nx + nz], rows, d), "x_next": v[nx + nz : 2 * nx + nz],
             "kp": v[o : o + M], "kc": v[o + M : o + 2 * M], "h": c * v[-1] / K}
    return v, c, parts


def _stage_outputs(parts, defects, x_end, q, g):
    """A stage's ``(r, terms)`` from its interval's defects, end state, quadrature and path constraints (the inequalities last)."""
    return ca.vertcat(defects, x_end - parts["x_next"], g), q


def transcribe(method, problem) -> Transcription:
    K, d, nx = int(method.intervals), int(method.degree), problem.model.n_states
    n_int = phases(problem) * K
    g = method.grading(problem)
    v = VariableBlocks()
    v.add("X", (nx, n_int + 1))
    v.blocks["X"].lower[:, 0] = problem.x0
    v.blocks["X"].upper[:, 0] = problem.x0
    second = method.form == "second-order"
    if second:
        _, vel_rows = second_order_split(problem.model)
    rows = nx // 2 if second else nx
    v.add("Z", (rows, d * n_int))
    if g > 0:
        v.add("Z_start", (rows, d * g))  # collocation points of elements 1..g of the graded first interval
        v.add("X_start", (nx, g))  # states between its elements
    control_blocks(problem, v, K)
    pos = positions(v)

    def columns(block, count):  # (rows, d * count) -> (rows * d, count): vec of each element's d columns
        return block.reshape(block.shape[0], count, d).transpose(0, 2, 1).reshape(-1, count, order="F")

    Zcols = columns(pos["Z"], n_int)
    if g > 0:
        Zcols = np.hstack([Zcols[:, :1], columns(pos["Z_start"], g), Zcols[:, 1:]])
    starts, ends, control, fraction = element_layout(pos, n_int, g)
    inputs = np.vstack([starts, Zcols, ends, pos["kappa_p"][:, control], pos["kappa_c"][:, control], time_inputs(problem, pos, control, K)])
    lift = stage_lift(method, problem) if second else None
    tau = coefficients(method)[0]
    fr = start_fractions(g)
    el_starts = np.concatenate([[0.0], np.cumsum(fr)[:-1]])
    path = interval_rows(problem)
    equalities = (rows * d + nx) if path is not None else None  # defects, then continuity; the path constraints after
    column_starts = np.concatenate([el_starts, np.arange(1, n_int)])
    stages = [Stage("interval", stage_function(method, problem), inputs, fraction[None, :], lift=lift, n_equalities=equalities,
                    constraints=path, points=constraint_points(method), times=column_times(problem, method, column_starts),
                    intervals=control)]
    stages.extend(end_stage(problem, pos, K))

    def start_times(final_time):  # times inside the graded first interval, for the warm start
        h = final_time / K
        return np.concatenate([h * (el_starts[e] + fr[e] * tau[1:]) for e in range(g + 1)] + [h * el_starts[1:]])

    def fill(states_at, grids):
        times = np.concatenate([grid[k] + (grid[1] - grid[0]) * tau[1:] for grid in grids for k in range(K)])
        h = grids[0][1] - grids[0][0]  # the first phase's intervals (the graded first interval is its first)
        if g > 0:  # the first interval's first element
            times[:d] = h * fr[0] * tau[1:]
        colloc = states_at(times).T
        out = {"X": states_at(joined(grids)).T, "Z": colloc[vel_rows] if second else colloc}
        if g > 0:
            zs = states_at(np.concatenate([h * (el_starts[e] + fr[e] * tau[1:]) for e in range(1, g + 1)])).T
            out["Z_start"] = zs[vel_rows] if second else zs
            out["X_start"] = states_at(h * el_starts[1:]).T
        return out

    tr = assemble(problem, method, v, stages, fill)
    tr.point_spacing = float(np.max(np.diff(np.concatenate([[0.0], tau[1:], [1.0]]))))
    tr.start_grading = g
    tr.extra_times = start_times if g > 0 else None
    return tr


"""The graded first interval: how many halvings resolve a stiff start (agents that begin very close).

When two agents start close, the flocking repulsion psi_e ~ 1/r^4 (or f_e ~ 1/r^2) drives a transient
of a few milliseconds.  Both transcriptions and the reduced space then split their first control
interval into ``g + 1`` geometrically graded pieces (``h 2^-g, h 2^-g, h 2^-(g-1), ..., h/2``; one
control value), g chosen from the initial stiffness (:func:`initial_stiffness`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["initial_stiffness", "start_fractions", "element_layout", "resolve_grading", "horizon_length"]


def initial_stiffness(problem) -> float:
    """Rate of the fastest position mode at the initial state, 1/s: ``sqrt(rho(d acc / d pos))``.

    The model is ``pos' = vel``, ``vel' = acc(pos, u) - nu vel``: the friction
    modes are linear and harmless to an L-stable scheme; the position modes
    grow or oscillate at ``sqrt(rho)``.  Large when two agents start close: the
    flocking repulsion ``psi_e ~ 1/r^4`` (or ``f_e ~ 1/r^2``) then drives a
    transient of a few milliseconds.  Figure 14's seeded herd has two evaders
    0.006 apart: about 370 1/s; Figure 13 about 1.4.  (kappa_p at its upper
    bound, kappa_c = 0.)
    """
    model = problem.model
    pos, vel = model.layout.position_rows().tolist(), model.layout.velocity_rows().tolist()
    if model.driver_repulsion == "mean":  # the pair lists' MX Jacobian: the model's SX one takes seconds for a large herd
        from ..pairs import pair_rhs

        x, kp, kc = ca.MX.sym("x", model.n_states), ca.MX.sym("kappa_p", model.n_drivers), ca.MX.sym("kappa_c", model.n_drivers)
        acc = pair_rhs(model)(x, kp, kc)[vel]
    else:
        x, kp, kc = model.symbols()
        acc = model.function()(x, kp, kc)[vel]
    jac = ca.Function("dacc_dpos", [x, kp, kc], [ca.jacobian(acc, x)[:, pos]])
    A = np.asarray(jac(problem.x0, np.full(model.n_drivers, problem.controls.pursuit[1]), np.zeros(model.n_drivers)))
    return float(np.sqrt(np.max(np.abs(np.linalg.eigvals(A)))))


def start_fractions(grading: int) -> np.ndarray:
    """Lengths (fractions of h) of the pieces of a geometrically graded first interval: ``2^-g, 2^-g, 2^-(g-1), ..., 1/2``."""
    g = int(grading)
    return np.array([2.0**-g] + [2.0 ** -(g - i) for i in range(g)]) if g > 0 else np.ones(1)


def element_layout(pos: dict, K: int, g: int):
    """Columns of the interval stage: the first interval's ``g + 1`` graded elements, then intervals 1..K-1.

    Returns ``(starts, ends, control, fraction)``: per column, the NLP positions of its start and end state,
    the control interval it belongs to and its length as a fraction of h.
    """
    fr = start_fractions(g)
    X = pos["X"]
    if g > 0:
        Xs = pos["X_start"]
        starts = np.hstack([X[:, :1], Xs, X[:, 1:-1]])
        ends = np.hstack([Xs, X[:, 1:]])
    else:
        starts, ends = X[:, :-1], X[:, 1:]
    control = np.concatenate([np.zeros(g + 1, dtype=np.int64), np.arange(1, K)])
    fraction = np.concatenate([fr, np.ones(K - 1)])
    return starts, ends, control, fraction


def resolve_grading(value, problem, h: float, allowed: float) -> int:
    """The number of halvings of the first interval: given, or the least that makes ``h 2^-g lambda_0 <= allowed``."""
    if value is not None:
        return int(value)
    ratio = h * initial_stiffness(problem) / allowed
    return int(min(30, max(0, np.ceil(np.log2(ratio))))) if ratio > 1 else 0


def horizon_length(problem) -> float:
    """t_f for a fixed horizon; for a free one, its upper bound (the longest intervals); for waypoints, the longest phase."""
    if problem.kind == "waypoints":
        return float(problem.duration_bounds[1])
    h = problem.horizon
    return float(h.final_time) if h.final_time is not None else float(h.bounds[1])

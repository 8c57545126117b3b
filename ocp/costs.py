"""The one pricing of a trajectory: each problem's cost terms, written once as CasADi expressions of a view.

J is a sum of named terms (:data:`TERM_NAMES`), each as it enters J, plus the paper's unweighted
running cost ``running_unweighted`` = (1/M) sum_j int kappa_c_j^2 dt, which J does not count (weight 0).
A term is the integral of a running *integrand* over [0, t_f], a *terminal* value at t_f, or for a
waypoints problem a value at each phase end.  :func:`pricing` writes them for a problem in the
:class:`ocp.view.View` of one time; every place that prices a trajectory evaluates these functions:
the transcriptions' stage costs (by their own quadrature), the reduced space's rollout, the
verification's re-simulation and the closed loop's plant (as CVODES quadratures), the feedback
comparisons and the results' repricing.

Guidance (the paper's OCP0)::

    terminal = (1/N) sum_i |u_ei(t_f) - u_f|^2,  running = delta_running (1/M) sum_j int kappa_c_j^2,  time = delta_time t_f

Stabilisation (Section 4.4)::

    evaders = int (1/N) sum_i |u_ei - u_f|^2
    state   = delta_state int [ (1/N) sum_i |u_ei'|^2 + (1/M) sum_j (|u_dj - u_f|^2 + |u_dj'|^2) ]
    running = delta_running int (1/M) sum_j kappa_c_j^2

Waypoints: ``waypoints`` = weight sum_p (1/N) sum_i |u_ei(T_1 + ... + T_p) - w_p|^2, running, and time =
delta_time sum_p T_p.  ``driver_terms = "sum"`` multiplies each driver average (1/M) sum_j by M
(``problem.driver_factor``; the unweighted running cost stays the mean).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .view import View

__all__ = ["TERM_NAMES", "Pricing", "pricing", "price", "price_run", "stage_cost_function"]

# The cost terms of each problem kind, as they enter J, plus the paper's unweighted running cost.
TERM_NAMES = {
    "stabilization": ("evaders", "state", "running", "running_unweighted"),
    "guidance": ("terminal", "running", "time", "running_unweighted"),
    "waypoints": ("waypoints", "running", "time", "running_unweighted"),
}
UNWEIGHTED = "running_unweighted"


@dataclass(frozen=True)
class Pricing:
    """A problem's cost terms as functions (SX), in the order of ``names``.

    Attributes
    ----------
    names : the terms (``TERM_NAMES[kind]``)
    weights : (n,) each term's weight in J: 1, and 0 for ``running_unweighted``
    integrand : ``(x, kappa_p, kappa_c) -> (n,)``, the running part of each term per unit time
    terminal : ``(x, t_f) -> (n,)``, the part of each term at the final time, or None (stabilisation)
    phase_end : ``(x, T_p, w_p) -> (n,)``, the part of each term at the end of phase p (waypoints), or None
    """

    names: tuple
    weights: np.ndarray
    integrand: ca.Function
    terminal: ca.Function | None
    phase_end: ca.Function | None

    def total(self, values) -> float:
        """J from the terms' values (in the order of ``names``)."""
        return float(np.dot(self.weights, np.asarray(values, float).ravel()))

    def as_dict(self, values) -> dict:
        """``{"total": J, name: value, ...}`` from the terms' values; ``running_unweighted`` among them."""
        values = np.asarray(values, float).ravel()
        return {"total": self.total(values)} | {name: float(v) for name, v in zip(self.names, values)}


def _controls_mean_square(view: View):
    """(1/M) sum_j kappa_c_j^2."""
    return ca.sumsqr(view.kappa_c) / view.n_drivers


def _user_cost_rows(problem, view: View):
    """The user's cost terms (:mod:`ocp.terms`): ``(names, running rows, terminal rows)``, each row weighted as it enters J.

    A soft path constraint is the penalty ``weight int max(0, g)^2 dt``, a soft terminal constraint ``weight max(0, g)^2``
    (squared hinges: once differentiable, zero where the constraint holds)."""
    names, running, terminal = [], [], []
    for term in problem.terms:
        if term.kind == "running":
            names.append(term.name), running.append(term.weight * term.f(view)), terminal.append(0)
        elif term.kind == "terminal-cost":
            names.append(term.name), running.append(0), terminal.append(term.weight * term.f(view))
        elif term.kind == "path" and not term.hard:
            names.append(term.name), running.append(term.weight * ca.sumsqr(ca.fmax(0, term.g(view)))), terminal.append(0)
        elif term.kind == "terminal" and not term.hard:
            names.append(term.name), running.append(0), terminal.append(term.weight * ca.sumsqr(ca.fmax(0, term.g(view))))
    return names, running, terminal


def pricing(problem) -> Pricing:
    """The cost terms of ``problem`` (a guidance, stabilisation or waypoints problem; module docstring), its user's cost
    terms (:mod:`ocp.terms`) after J's own."""
    model, kind = problem.model, problem.kind
    x, kp, kc = model.symbols()
    view = View(model, x, kp, kc)
    user_names, user_running, user_terminal = _user_cost_rows(problem, view)
    names = TERM_NAMES[kind] + tuple(user_names)
    weights = np.array([0.0 if name == UNWEIGHTED else 1.0 for name in names])
    kc2 = _controls_mean_square(view)
    running = problem.running_weight * kc2
    if kind == "stabilization":
        target = ca.DM(problem.target)
        evaders = view.mean_square_distance(view.evader_positions, target)
        speeds = sum(ca.sumsqr(v) for v in view.evader_velocities) / view.n_evaders
        drivers = sum(ca.sumsqr(p - target) + ca.sumsqr(v) for p, v in zip(view.driver_positions, view.driver_velocities)) / view.n_drivers
        own = [evaders, problem.delta_state * (speeds + problem.driver_factor * drivers), running, kc2]
    else:
        own = [0, running, 0, kc2]
    integrand_fun = ca.Function("integrand", [x, kp, kc], [ca.vertcat(*own, *user_running)], ["x", "kappa_p", "kappa_c"], ["l"])
    # The terminal terms take the final state alone: the controls at t_f are not a variable of it.
    final = View(model, x)
    _, _, user_terminal = _user_cost_rows(problem, final)
    tf = ca.SX.sym("t_f")
    terminal = phase_end = None
    if kind == "guidance":
        miss = final.mean_square_distance(final.evader_positions, ca.DM(problem.target))
        own_terminal = [miss, 0, problem.delta_time * tf, 0]
    else:
        own_terminal = [0, 0, 0, 0]
    if kind == "guidance" or any(t.kind == "terminal-cost" or (t.kind == "terminal" and not t.hard) for t in problem.terms):
        terminal = ca.Function("terminal", [x, tf], [ca.vertcat(*own_terminal, *user_terminal)], ["x", "t_f"], ["terms"])
    if kind == "waypoints":
        T, w = ca.SX.sym("T_p"), ca.SX.sym("w_p", 2)
        miss = problem.waypoint_weight * final.mean_square_distance(final.evader_positions, w)
        phase_end = ca.Function("phase_end", [x, T, w], [ca.vertcat(miss, 0, problem.delta_time * T, 0, *[0] * len(user_names))],
                                ["x", "T_p", "w_p"], ["terms"])
    return Pricing(names, weights, integrand_fun, terminal, phase_end)


def stage_cost_function(problem) -> ca.Function:
    """The state-dependent running terms of a stabilisation problem, ``(x) -> [evaders, state]`` (the first two
    entries of :attr:`Pricing.integrand`; they do not depend on the controls)."""
    if problem.terms:
        raise ValueError("stage_cost_function prices J's own stabilisation terms only; a problem with terms of its own is priced by pricing()")
    p = pricing(problem)
    x = ca.SX.sym("x", problem.model.n_states)
    zeros = ca.DM.zeros(problem.model.n_drivers)
    return ca.Function("stage_cost", [x], [p.integrand(x, zeros, zeros)[:2]], ["x"], ["l"])


def price(problem, integrals, final_state=None, final_time=None, phase_states=None, durations=None) -> dict:
    """The terms of a trajectory from what was integrated along it and its end: ``{"total": J, name: value, ...}``.

    ``integrals``: (n,) the integral of :attr:`Pricing.integrand` over the run (a CVODES quadrature, a transcription's
    quadrature); ``final_state``, ``final_time``: for the terminal terms; ``phase_states`` (P, n_x), ``durations`` (P,):
    for a waypoints problem's phase ends.  ``running_unweighted`` is among the keys (it does not enter ``total``).
    """
    p = pricing(problem)
    values = np.asarray(integrals, float).ravel().copy()
    if p.terminal is not None:
        values += np.asarray(p.terminal(np.asarray(final_state, float), float(final_time)), float).ravel()
    if p.phase_end is not None:
        for x, T, w in zip(np.asarray(phase_states, float), np.asarray(durations, float), np.asarray(problem.waypoints, float)):
            values += np.asarray(p.phase_end(x, float(T), w), float).ravel()
    return p.as_dict(values)


def price_run(problem, trajectory, integrals=None) -> dict:
    """J's terms (as they enter J, and ``total``) of a run that ends where it is judged -- a feedback law at its arrival, a
    plant's closed loop at its end: the integrals of :attr:`Pricing.integrand` along it (``trajectory.integrals`` of a
    :func:`models.simulate` run with that quadrature, or a plant run's ``integrals``) at its last row, its terminal terms
    at its last state and time."""
    q = np.asarray(trajectory.integrals if integrals is None else integrals, float)
    if q.ndim != 2 or q.shape[1] != len(pricing(problem).names):
        raise ValueError("price_run needs the run's integrals of the problem's own integrand (simulate(..., quadrature=pricing(problem).integrand))")
    terms = price(problem, q[-1], trajectory.final_state, trajectory.final_time)
    terms.pop(UNWEIGHTED)
    return terms

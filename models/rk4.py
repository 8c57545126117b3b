"""The classical fourth-order Runge--Kutta step, the one fixed-step integrator of gbr.

Multiple shooting integrates each interval by it; the warm starts' fits and the
waypoint scans roll it out over many steps.  The adaptive reference is CVODES
(:mod:`models.simulation`).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["rk4_step", "rk4_function"]


def rk4_step(f, x, kappa_p, kappa_c, h, quadrature=None):
    """One RK4 step of ``x' = f(x, kappa_p, kappa_c)`` over ``h`` with the controls held.

    With ``quadrature`` (a function of the state) also returns the step's integral of it,
    by the same four stages: ``(x_next, q)``.  Works on CasADi symbols and numbers alike.
    """
    k1 = f(x, kappa_p, kappa_c)
    k2 = f(x + h / 2 * k1, kappa_p, kappa_c)
    k3 = f(x + h / 2 * k2, kappa_p, kappa_c)
    k4 = f(x + h * k3, kappa_p, kappa_c)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if quadrature is None:
        return x_next
    l = quadrature
    return x_next, h / 6 * (l(x) + 2 * l(x + h / 2 * k1) + 2 * l(x + h / 2 * k2) + l(x + h * k3))


def rk4_function(model) -> ca.Function:
    """``rk4(x, kappa_p, kappa_c, h) -> x_next``: one step of the model as an SX ``casadi.Function``."""
    x, kp, kc = model.symbols()
    h = ca.SX.sym("h")
    return ca.Function("rk4", [x, kp, kc, h], [rk4_step(model.function(), x, kp, kc, h)], ["x", "kappa_p", "kappa_c", "h"], ["x_next"])

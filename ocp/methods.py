"""Transcription methods: how an optimal control problem becomes an NLP.

Both methods use K intervals of equal length ``h = t_f / K`` in physical time
(``t_f`` a decision variable when the horizon is free: the time-scaling of the
paper, ``t = t_f s`` with ``s`` in [0, 1]) and piecewise-constant controls, one
value per interval and driver.  A method object is stateless: ``transcribe``
builds and returns a new :class:`Transcription` each time.

Which to pick
-------------
* ``DirectCollocation(scheme="radau")`` (default): Radau IIA points are
  stiffly accurate (the last point is the interval end) and L-stable.  When a
  driver passes close to an evader, f_e ~ 1/r^2 makes the dynamics locally very
  stiff; Radau damps the resulting fast modes and IPOPT converges in tens of
  iterations.
* ``DirectCollocation(scheme="legendre")``: Gauss--Legendre points have a higher
  order (2d at the nodes instead of 2d - 1) but are only A-stable: the stiff
  modes are not damped (the stability function tends to +-1), the interval end
  is an extrapolation of the collocation polynomial, and the NLP is much harder
  for IPOPT.  Use it on smooth, non-stiff problems, or warm-started from a
  Radau solution.
* ``MultipleShooting(substeps=m)``: RK4 substeps per interval; fewer variables,
  denser blocks; robust from a simulated warm start.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from models import PiecewiseSchedule, simulate

from .problem import GuidanceProblem, StabilizationProblem
from .variables import VariableBlocks

__all__ = ["MultipleShooting", "DirectCollocation", "Transcription", "stage_cost_function", "METHODS"]


def stage_cost_function(problem) -> ca.Function:
    """Integrands of the stabilisation cost: ``(x) -> [evaders term, delta_state-weighted term]``."""
    model = problem.model
    L = model.layout
    x = ca.SX.sym("x", model.n_states)
    target = ca.DM(problem.target)
    ev = sum(ca.sumsqr(x[L.evader_position(i)] - target) for i in range(model.n_evaders)) / model.n_evaders
    ev_speed = sum(ca.sumsqr(x[L.evader_velocity(i)]) for i in range(model.n_evaders)) / model.n_evaders
    drv = sum(ca.sumsqr(x[L.driver_position(j)] - target) + ca.sumsqr(x[L.driver_velocity(j)]) for j in range(model.n_drivers)) / model.n_drivers
    return ca.Function("stage_cost", [x], [ca.vertcat(ev, problem.delta_state * (ev_speed + drv))], ["x"], ["l"])


def _quadrature_integrand(problem):
    if isinstance(problem, StabilizationProblem):
        return stage_cost_function(problem)
    x = ca.SX.sym("x", problem.model.n_states)
    return ca.Function("stage_cost", [x], [ca.DM.zeros(2)], ["x"], ["l"])


@dataclass
class Transcription:
    """An NLP built from a problem by a method, with named access to its variables.

    Attributes
    ----------
    nlp : dict with ``x``, ``f``, ``g`` (CasADi MX)
    variables : VariableBlocks (``X`` states at the K+1 nodes, ``kappa_p``/``kappa_c`` (M, K),
        ``t_f`` (1, 1), and method-specific blocks)
    lbg, ubg : constraint bounds
    cost_terms : Function ``w -> named cost terms`` (as they enter J)
    """

    problem: object
    method: object
    nlp: dict
    variables: VariableBlocks
    lbg: np.ndarray
    ubg: np.ndarray
    cost_terms: ca.Function
    fill_states: object  # (states_at, node_times) -> dict of state blocks

    def initial_guess(self, final_time: float, kappa_p: np.ndarray, kappa_c: np.ndarray) -> np.ndarray:
        """NLP vector for piecewise-constant controls (M, K) and ``final_time``: states by simulating them."""
        model = self.problem.model
        K = self.method.intervals
        grid = np.linspace(0.0, final_time, K + 1)
        schedule = PiecewiseSchedule(grid, kappa_p, kappa_c)
        times = self.method.state_times(final_time)
        traj = simulate(model, self.problem.x0, schedule, final_time, times=np.unique(np.concatenate([times, grid])))
        def states_at(ts):
            ts = np.ravel(ts)
            idx = np.clip(np.searchsorted(traj.times, ts - 1e-9), 0, len(traj.times) - 1)
            return traj.states[idx]

        values = {"kappa_p": kappa_p, "kappa_c": kappa_c, "t_f": final_time}
        values.update(self.fill_states(states_at, grid))
        return self.variables.pack(values)


def _control_blocks(problem, variables: VariableBlocks, K: int):
    M = problem.model.n_drivers
    kp = variables.add("kappa_p", (M, K), *problem.controls.pursuit)
    kc = variables.add("kappa_c", (M, K), *problem.controls.circumvention)
    if isinstance(problem, GuidanceProblem) and problem.horizon.free:
        tf = variables.add("t_f", (1, 1), *problem.horizon.bounds)
    else:
        t = problem.horizon.final_time
        tf = variables.add("t_f", (1, 1), t, t)
    return kp, kc, tf


def _objective(problem, X, kc, tf, quad, K):
    """Cost terms (as they enter J) as MX expressions."""
    model = problem.model
    M, N, L = model.n_drivers, model.n_evaders, model.layout
    h = tf / K
    running = problem.delta_running * h * ca.sum1(ca.sum2(kc**2)) / M
    running_unweighted = h * ca.sum1(ca.sum2(kc**2)) / M
    if isinstance(problem, GuidanceProblem):
        xf = X[:, -1]
        target = ca.DM(problem.target)
        terminal = sum(ca.sumsqr(xf[L.evader_position(i)] - target) for i in range(N)) / N
        terms = {"terminal": terminal, "running": running, "time": problem.delta_time * tf}
    else:
        terms = {"evaders": ca.sum2(quad[0, :]), "state": ca.sum2(quad[1, :]), "running": running}
    total = sum(terms.values())
    return total, {"total": total, **terms, "running_unweighted": running_unweighted}


@dataclass(frozen=True)
class MultipleShooting:
    """Multiple shooting: states at the K+1 nodes, ``substeps`` RK4 steps per interval.

    Parameters
    ----------
    intervals : int
        K, the number of control intervals.
    substeps : int
        RK4 steps per interval (the integration error falls as ``substeps**-4``).
    integrator : {"rk4", "cvodes"}
        "cvodes" integrates each interval adaptively (slower; for checking).
    """

    intervals: int = 100
    substeps: int = 4
    integrator: str = "rk4"

    name = "multiple-shooting"

    def __post_init__(self):
        if int(self.intervals) < 1:
            raise ValueError(f"intervals = {self.intervals} must be >= 1")
        if int(self.substeps) < 1:
            raise ValueError(f"substeps = {self.substeps} must be >= 1")
        if self.integrator not in ("rk4", "cvodes"):
            raise ValueError(f"integrator {self.integrator!r}: use 'rk4' or 'cvodes'")

    def describe(self) -> dict:
        return {"transcription": self.name, "intervals": int(self.intervals), "substeps": int(self.substeps), "integrator": self.integrator}

    def state_times(self, final_time: float) -> np.ndarray:
        return np.linspace(0.0, final_time, self.intervals + 1)

    def interval_function(self, problem) -> ca.Function:
        """``(x, kappa_p, kappa_c, h) -> (x_next, quadrature)`` over one interval."""
        model = problem.model
        f = model.function()
        l = _quadrature_integrand(problem)
        x, kp, kc = model.symbols()
        h = ca.SX.sym("h")
        if self.integrator == "cvodes":
            # Cost quadrature by CVODES too, so the two integrators see the same problem.
            tau_h = ca.SX.sym("h")
            dae = {"x": x, "p": ca.vertcat(kp, kc, tau_h), "ode": tau_h * f(x, kp, kc), "quad": tau_h * l(x)}
            integ = ca.integrator("interval", "cvodes", dae, 0.0, 1.0, {"reltol": 1e-10, "abstol": 1e-10})
            xm, km, cm, hm = ca.MX.sym("x", x.shape), ca.MX.sym("kp", kp.shape), ca.MX.sym("kc", kc.shape), ca.MX.sym("h")
            out = integ(x0=xm, p=ca.vertcat(km, cm, hm))
            return ca.Function("interval", [xm, km, cm, hm], [out["xf"], out["qf"]], ["x", "kappa_p", "kappa_c", "h"], ["x_next", "q"])
        m = int(self.substeps)
        dt = h / m
        xk, q = x, ca.DM.zeros(2)
        for _ in range(m):
            k1 = f(xk, kp, kc)
            k2 = f(xk + dt / 2 * k1, kp, kc)
            k3 = f(xk + dt / 2 * k2, kp, kc)
            k4 = f(xk + dt * k3, kp, kc)
            q = q + dt / 6 * (l(xk) + 2 * l(xk + dt / 2 * k1) + 2 * l(xk + dt / 2 * k2) + l(xk + dt * k3))
            xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function("interval", [x, kp, kc, h], [xk, q], ["x", "kappa_p", "kappa_c", "h"], ["x_next", "q"])

    def transcribe(self, problem) -> Transcription:
        K, nx = int(self.intervals), problem.model.n_states
        v = VariableBlocks()
        x0 = problem.x0
        X = v.add("X", (nx, K + 1))
        v.blocks["X"].lower[:, 0] = x0
        v.blocks["X"].upper[:, 0] = x0
        kp, kc, tf = _control_blocks(problem, v, K)
        step = self.interval_function(problem).map(K)
        x_next, quad = step(X[:, :-1], kp, kc, tf / K)
        g = ca.vec(x_next - X[:, 1:])
        total, terms = _objective(problem, X, kc, tf, quad, K)
        nlp = {"x": v.vector, "f": total, "g": g}
        cost_terms = ca.Function("cost_terms", [v.vector], list(terms.values()), ["w"], list(terms.keys()))

        def fill(states_at, grid):
            return {"X": states_at(grid).T}

        return Transcription(problem, self, nlp, v, np.zeros(g.numel()), np.zeros(g.numel()), cost_terms, fill)


def _collocation_points(degree: int, scheme: str) -> np.ndarray:
    return np.asarray(ca.collocation_points(degree, scheme))


@dataclass(frozen=True)
class DirectCollocation:
    """Direct collocation: a degree-``d`` polynomial per interval through ``d`` collocation points.

    Parameters
    ----------
    intervals : int
        K, the number of control intervals (one control value per interval).
    degree : int
        d, the number of collocation points per interval.
    scheme : {"radau", "legendre"}
        Radau IIA (default; order 2d - 1 at the nodes, stiffly accurate) or
        Gauss--Legendre (order 2d, only A-stable); see the module docstring.
    """

    intervals: int = 100
    degree: int = 3
    scheme: str = "radau"

    name = "collocation"

    def __post_init__(self):
        if int(self.intervals) < 1:
            raise ValueError(f"intervals = {self.intervals} must be >= 1")
        if not 1 <= int(self.degree) <= 9:
            raise ValueError(f"degree = {self.degree} must be between 1 and 9")
        if self.scheme not in ("radau", "legendre"):
            raise ValueError(f"scheme {self.scheme!r}: use 'radau' or 'legendre'")

    def describe(self) -> dict:
        return {"transcription": self.name, "intervals": int(self.intervals), "degree": int(self.degree), "scheme": self.scheme}

    def coefficients(self):
        """Collocation points tau (d,), derivative matrix C (d+1, d), end weights D (d+1,), quadrature B (d+1,)."""
        d = int(self.degree)
        tau = np.append(0.0, _collocation_points(d, self.scheme))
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

    def state_times(self, final_time: float) -> np.ndarray:
        K = int(self.intervals)
        tau = self.coefficients()[0]
        h = final_time / K
        return np.concatenate([k * h + h * tau for k in range(K)] + [[final_time]])

    def interval_function(self, problem) -> ca.Function:
        """``(x, Z, kappa_p, kappa_c, h) -> (defects, x_end, quadrature)`` on one interval."""
        model = problem.model
        f = model.function()
        l = _quadrature_integrand(problem)
        d, nx = int(self.degree), model.n_states
        tau, C, D, B = self.coefficients()
        x, kp, kc = model.symbols()
        Z = ca.SX.sym("Z", nx, d)
        h = ca.SX.sym("h")
        pts = [x] + [Z[:, j] for j in range(d)]
        defects, q = [], ca.DM.zeros(2)
        for j in range(1, d + 1):
            slope = sum(C[r, j] * pts[r] for r in range(d + 1))
            defects.append(slope - h * f(pts[j], kp, kc))
            q = q + B[j] * h * l(pts[j])
        x_end = sum(D[r] * pts[r] for r in range(d + 1))
        return ca.Function(
            "interval", [x, Z, kp, kc, h], [ca.vertcat(*defects), x_end, q], ["x", "Z", "kappa_p", "kappa_c", "h"], ["defects", "x_end", "q"]
        )

    def transcribe(self, problem) -> Transcription:
        K, d, nx = int(self.intervals), int(self.degree), problem.model.n_states
        v = VariableBlocks()
        X = v.add("X", (nx, K + 1))
        v.blocks["X"].lower[:, 0] = problem.x0
        v.blocks["X"].upper[:, 0] = problem.x0
        Z = v.add("Z", (nx, d * K))
        kp, kc, tf = _control_blocks(problem, v, K)
        step = self.interval_function(problem).map(K)
        defects, x_end, quad = step(X[:, :-1], Z, kp, kc, tf / K)
        g = ca.veccat(defects, x_end - X[:, 1:])
        total, terms = _objective(problem, X, kc, tf, quad, K)
        nlp = {"x": v.vector, "f": total, "g": g}
        cost_terms = ca.Function("cost_terms", [v.vector], list(terms.values()), ["w"], list(terms.keys()))
        tau = self.coefficients()[0]

        def fill(states_at, grid):
            h = grid[1] - grid[0]
            colloc = states_at(np.concatenate([grid[k] + h * tau[1:] for k in range(K)])).T
            return {"X": states_at(grid).T, "Z": colloc}

        return Transcription(problem, self, nlp, v, np.zeros(g.numel()), np.zeros(g.numel()), cost_terms, fill)


METHODS = {"multiple-shooting": MultipleShooting, "collocation": DirectCollocation}

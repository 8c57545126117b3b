"""Transcription methods: how an optimal control problem becomes an NLP.

Both methods use K intervals of equal length ``h = t_f / K`` in physical time
(``t_f`` a decision variable when the horizon is free: the time-scaling of the
paper, ``t = t_f s`` with ``s`` in [0, 1]) and piecewise-constant controls, one
value per interval and driver.  A waypoints problem has P phases of K intervals
each, phase p's of length ``T_p / K`` (the durations ``T = (T_1, ..., T_P)`` are
the time variables, ``method.intervals`` counts per phase), and a waypoint cost
at every phase end.  A method object is stateless: ``transcribe``
builds and returns a new :class:`Transcription` each time.

Every NLP is a sum of *stages*: one small function per interval (or one for the
terminal cost), mapped over the K intervals, each reading its own slice of the
NLP vector (:class:`Stage`).  Its constraints are stacked and its cost terms
summed.  :mod:`ocp.derivatives` differentiates one stage symbolically and
assembles the sparse Jacobian and Hessian of the whole NLP from the K mapped
copies, which is what makes large herds affordable.

Which to pick
-------------
* ``DirectCollocation(scheme="radau")`` (default for guidance): Radau IIA
  points are stiffly accurate (the last point is the interval end) and
  L-stable.  When a driver passes close to an evader, f_e ~ 1/r^2 makes the
  dynamics locally very stiff; Radau damps the resulting fast modes and IPOPT
  converges in tens of iterations.  Its derivatives are cheap (the model's, at
  the collocation points), but each interval adds ``(d + 1) n_x`` variables
  with dense blocks, so the linear algebra grows like ``K (d n_x)^3``.
* ``DirectCollocation(scheme="legendre")``: Gauss--Legendre points have a higher
  order (2d at the nodes instead of 2d - 1) but are only A-stable: the stiff
  modes are not damped (the stability function tends to +-1), the interval end
  is an extrapolation of the collocation polynomial, and the NLP is much harder
  for IPOPT.  Use it on smooth, non-stiff problems, or warm-started from a
  Radau solution.
* ``form="second-order"`` (the default) or ``"first-order"``: the model is
  ``position' = velocity``, so the positions at the collocation points are the
  integral of the velocity polynomial and need not be variables.  The
  second-order form keeps only the velocities there: the same discrete
  solution with half the collocation variables (results/tuning.md times both).
* ``MultipleShooting(substeps=m)``: RK4 substeps per interval; fewer variables,
  a cheap KKT system, but the derivatives of an RK4 step are dense in the
  state, so each Jacobian and Hessian costs ``O(n_x)`` sweeps through
  ``4 m`` model evaluations: fine for a few agents, slow for a herd.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from models import PiecewiseSchedule, simulate
from models.rk4 import rk4_step

from .problem import GuidanceProblem, StabilizationProblem, WaypointsProblem
from .variables import VariableBlocks

__all__ = ["MultipleShooting", "DirectCollocation", "Transcription", "Stage", "stage_cost_function", "METHODS", "TERM_NAMES"]

# Cost terms of each problem kind, as they enter J, plus the paper's unweighted running cost.
TERM_NAMES = {
    "stabilization": ("evaders", "state", "running", "running_unweighted"),
    "guidance": ("terminal", "running", "time", "running_unweighted"),
    "waypoints": ("waypoints", "running", "time", "running_unweighted"),
}


def stage_cost_function(problem) -> ca.Function:
    """Integrands of the stabilisation cost: ``(x) -> [evaders term, delta_state-weighted term]``.

    The drivers' part is their average, times ``problem.driver_factor`` (M when ``driver_terms = "sum"``)."""
    model = problem.model
    L = model.layout
    x = ca.SX.sym("x", model.n_states)
    target = ca.DM(problem.target)
    ev = sum(ca.sumsqr(x[L.evader_position(i)] - target) for i in range(model.n_evaders)) / model.n_evaders
    ev_speed = sum(ca.sumsqr(x[L.evader_velocity(i)]) for i in range(model.n_evaders)) / model.n_evaders
    drv = sum(ca.sumsqr(x[L.driver_position(j)] - target) + ca.sumsqr(x[L.driver_velocity(j)]) for j in range(model.n_drivers)) / model.n_drivers
    return ca.Function("stage_cost", [x], [ca.vertcat(ev, problem.delta_state * (ev_speed + problem.driver_factor * drv))], ["x"], ["l"])


def _quadrature_integrand(problem):
    if isinstance(problem, StabilizationProblem):
        return stage_cost_function(problem)
    x = ca.SX.sym("x", problem.model.n_states)
    return ca.Function("stage_cost", [x], [ca.DM.zeros(2)], ["x"], ["l"])


@dataclass
class Stage:
    """One block of the NLP, repeated ``count`` times (once per interval, or once).

    Attributes
    ----------
    name : str
    fun : casadi.Function
        ``(v, c) -> (r, terms)``: ``v`` the stage's own variables (a column),
        ``c`` constant data of the column (e.g. the length of a collocation
        element as a fraction of h), ``r`` its constraint residuals (``r = 0``),
        ``terms`` its contribution to each cost term (``TERM_NAMES[kind]``).
        SX where possible.
    inputs : int array (n_v, count)
        Where column ``k`` of ``v`` sits in the NLP vector.
    params : float array (n_c, count)
        Column ``k`` of ``c``.
    rows : int array (n_r, count)
        Where column ``k`` of ``r`` sits in the constraint vector (set by the assembly).
    lift : (casadi.Function, casadi.Function) or None
        ``(inner, aux)`` with ``fun(v, c) = inner(v, aux(v, c), c)``: ``aux``
        cheap (at most bilinear in ``v``), ``inner`` nonlinear in its middle
        argument only through point-local blocks.  Lets
        :func:`ocp.derivatives.nlp_derivatives` differentiate through the
        chain rule (second-order collocation: ``aux`` gives the positions at
        the collocation points, which couple all of an interval's velocities).
    """

    name: str
    fun: ca.Function
    inputs: np.ndarray
    params: np.ndarray
    rows: np.ndarray = field(default=None)
    lift: tuple | None = None

    @property
    def count(self) -> int:
        return int(self.inputs.shape[1])

    @property
    def n_residuals(self) -> int:
        return int(self.fun.size1_out(0))

    def columns(self, w):
        """The stage's inputs read from the NLP vector ``w``: (n_v, count), column k for copy k."""
        n_v, count = self.inputs.shape
        return ca.reshape(w[self.inputs.ravel(order="F").tolist()], n_v, count)


@dataclass
class Transcription:
    """An NLP built from a problem by a method, with named access to its variables.

    Attributes
    ----------
    nlp : dict with ``x``, ``f``, ``g`` (CasADi MX)
    variables : VariableBlocks (``X`` states at the P K + 1 nodes, ``kappa_p``/``kappa_c`` (M, P K),
        the time variables ``time_block`` (``t_f`` (1, 1), or a waypoints problem's phase
        durations ``T`` (1, P)), and method-specific blocks)
    lbg, ubg : constraint bounds
    cost_terms : Function ``w -> named cost terms`` (as they enter J)
    stages : list of :class:`Stage`, the blocks the NLP is the sum of
    term_weights : (n_terms,) weight of each term of ``TERM_NAMES[kind]`` in J
    time_block : name of the block of time variables: ``"t_f"``, or ``"T"`` (the P phase durations)
    phases : P, the number of phases (1 but for a waypoints problem), each of ``method.intervals`` intervals
    """

    problem: object
    method: object
    nlp: dict
    variables: VariableBlocks
    lbg: np.ndarray
    ubg: np.ndarray
    cost_terms: ca.Function
    fill_states: object  # (states_at, phase grids) -> dict of state blocks
    stages: list = field(default_factory=list)
    term_weights: np.ndarray = field(default=None)
    start_grading: int = 0
    extra_times: object = None  # first phase's duration (t_f) -> more times at which fill_states reads states
    ipopt_added: dict = field(default_factory=dict)  # the IPOPT options gbr added (set by ocp.engine.build_solver)
    time_block: str = "t_f"
    phases: int = 1

    @property
    def kind(self) -> str:
        return self.problem.kind

    @property
    def term_names(self) -> tuple:
        return TERM_NAMES[self.kind]

    @property
    def phase_ends(self) -> np.ndarray:
        """Node indices of the phase ends (``K, 2K, ..., P K``; for one phase the last node)."""
        K = int(self.method.intervals)
        return K * np.arange(1, self.phases + 1)

    def durations(self, w) -> np.ndarray:
        """The time variables of the NLP vector ``w``: ``[t_f]`` or the P phase durations, (P,)."""
        return np.asarray(self.variables.unpack(w)[self.time_block], float).ravel()

    def phase_grids(self, durations) -> list:
        """Each phase's K + 1 node times (physical, from 0) for the time variables ``durations`` (t_f or the T_p)."""
        K = int(self.method.intervals)
        ends = np.cumsum(np.atleast_1d(np.asarray(durations, float)).ravel())
        starts = np.concatenate([[0.0], ends[:-1]])
        return [np.linspace(a, b, K + 1) for a, b in zip(starts, ends)]

    def node_times(self, durations) -> np.ndarray:
        """The P K + 1 node times for the time variables ``durations``: ``linspace(0, t_f, K + 1)`` for one phase."""
        return _joined(self.phase_grids(durations))

    def initial_guess(self, durations, kappa_p: np.ndarray, kappa_c: np.ndarray) -> np.ndarray:
        """NLP vector for piecewise-constant controls (M, P K) and the time variables (t_f, or the P phase
        durations): states by simulating the controls."""
        model = self.problem.model
        durations = np.atleast_1d(np.asarray(durations, float)).ravel()
        grids = self.phase_grids(durations)
        grid = _joined(grids)
        schedule = PiecewiseSchedule(grid, kappa_p, kappa_c)
        times = np.concatenate([g[0] + self.method.state_times(T) for g, T in zip(grids, durations)])
        if self.extra_times is not None:
            times = np.concatenate([times, self.extra_times(durations[0])])
        traj = simulate(model, self.problem.x0, schedule, float(grid[-1]), times=np.unique(np.concatenate([times, grid])))

        def states_at(ts):
            ts = np.ravel(ts)
            idx = np.clip(np.searchsorted(traj.times, ts - 1e-9), 0, len(traj.times) - 1)
            return traj.states[idx]

        values = {"kappa_p": kappa_p, "kappa_c": kappa_c, self.time_block: durations.reshape(self.variables.shape(self.time_block))}
        values.update(self.fill_states(states_at, grids))
        return self.variables.pack(values)


def _joined(grids) -> np.ndarray:
    """The node times of consecutive phase grids (each phase's end is the next one's start)."""
    return np.concatenate([g[:-1] for g in grids] + [grids[-1][-1:]])


# --------------------------------------------------------------------------- building blocks


def _phases(problem) -> int:
    """P: one phase per waypoint, else 1."""
    return problem.phases if isinstance(problem, WaypointsProblem) else 1


def _control_blocks(problem, variables: VariableBlocks, K: int):
    """The controls of the ``P K`` intervals (K per phase) and the time variables: ``t_f``, or the phase durations ``T``."""
    M, n = problem.model.n_drivers, _phases(problem) * K
    kp = variables.add("kappa_p", (M, n), *problem.controls.pursuit)
    kc = variables.add("kappa_c", (M, n), *problem.controls.circumvention)
    if isinstance(problem, WaypointsProblem):
        tf = variables.add("T", (1, problem.phases), *problem.duration_bounds)
    elif isinstance(problem, GuidanceProblem) and problem.horizon.free:
        tf = variables.add("t_f", (1, 1), *problem.horizon.bounds)
    else:
        t = problem.horizon.final_time
        tf = variables.add("t_f", (1, 1), t, t)
    return kp, kc, tf


def _positions(variables: VariableBlocks) -> dict:
    """Each block's entries' positions in the NLP vector (int arrays of the block's shape)."""
    n = variables.vector.numel()
    return {name: np.rint(block).astype(np.int64) for name, block in variables.unpack(np.arange(n, dtype=float)).items()}


def _time_inputs(problem, pos, control, K) -> np.ndarray:
    """The last input of each interval column: t_f, or the duration T_p of the column's phase (its control interval // K)."""
    block = pos["T"] if isinstance(problem, WaypointsProblem) else pos["t_f"]
    return block[0, np.asarray(control) // K][None, :]


def _evader_mean_square(model, x, point):
    """(1/N) sum_i |u_ei - point|^2 of a state ``x`` (CasADi)."""
    L, N = model.layout, model.n_evaders
    return sum(ca.sumsqr(x[L.evader_position(i)] - point) for i in range(N)) / N


def _interval_terms(problem, q, kc, h):
    """Cost terms of one interval (SX): quadrature ``q`` (2,) of the stage cost, controls ``kc`` (M,), length ``h``."""
    M = problem.model.n_drivers
    kc2 = ca.sumsqr(kc) / M
    if isinstance(problem, StabilizationProblem):
        return ca.vertcat(q[0], q[1], problem.running_weight * h * kc2, h * kc2)
    return ca.vertcat(0, problem.running_weight * h * kc2, 0, h * kc2)


def _end_stage(problem, pos, K) -> Stage | None:
    """The cost at the end of the horizon (guidance) or of every phase (waypoints); None for stabilisation."""
    if isinstance(problem, WaypointsProblem):
        return _waypoint_stage(problem, pos, K)
    return _terminal_stage(problem, pos, K)


def _waypoint_stage(problem, pos, K) -> Stage:
    """Waypoints: each phase's miss and the price of its duration, on ``(X[:, p K], T_p)``, mapped over the P phases.

    The stage's constant data is the phase's waypoint."""
    model = problem.model
    xp, Tp, wp = ca.SX.sym("x_p", model.n_states), ca.SX.sym("T_p"), ca.SX.sym("w_p", 2)
    terms = ca.vertcat(problem.waypoint_weight * _evader_mean_square(model, xp, wp), 0, problem.delta_time * Tp, 0)
    fun = ca.Function("waypoint", [ca.vertcat(xp, Tp), wp], [ca.SX(0, 1), terms], ["v", "c"], ["r", "terms"])
    inputs = np.vstack([pos["X"][:, K::K], pos["T"]])
    return Stage("waypoint", fun, inputs, np.asarray(problem.waypoints, float).T.copy())


def _terminal_stage(problem, pos, K) -> Stage | None:
    """Guidance: the terminal miss and the price of time, on ``(X[:, K], t_f)``."""
    if not isinstance(problem, GuidanceProblem):
        return None
    model = problem.model
    xf = ca.SX.sym("x_f", model.n_states)
    tf = ca.SX.sym("t_f")
    terminal = _evader_mean_square(model, xf, ca.DM(problem.target))
    terms = ca.vertcat(terminal, 0, problem.delta_time * tf, 0)
    v = ca.vertcat(xf, tf)
    fun = ca.Function("terminal", [v, ca.SX.sym("c", 0)], [ca.SX(0, 1), terms], ["v", "c"], ["r", "terms"])
    inputs = np.concatenate([pos["X"][:, K], pos["t_f"].ravel()])[:, None]
    return Stage("terminal", fun, inputs, np.zeros((0, 1)))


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
    pos = model.layout.position_rows().tolist()
    x, kp, kc = model.symbols()
    acc = model.function()(x, kp, kc)[model.layout.velocity_rows().tolist()]
    jac = ca.Function("dacc_dpos", [x, kp, kc], [ca.jacobian(acc, x)[:, pos]])
    A = np.asarray(jac(problem.x0, np.full(model.n_drivers, problem.controls.pursuit[1]), np.zeros(model.n_drivers)))
    return float(np.sqrt(np.max(np.abs(np.linalg.eigvals(A)))))


def start_fractions(grading: int) -> np.ndarray:
    """Lengths (fractions of h) of the pieces of a geometrically graded first interval: ``2^-g, 2^-g, 2^-(g-1), ..., 1/2``."""
    g = int(grading)
    return np.array([2.0**-g] + [2.0 ** -(g - i) for i in range(g)]) if g > 0 else np.ones(1)


def _element_layout(pos: dict, K: int, g: int):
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


def _resolve_grading(value, problem, h: float, allowed: float) -> int:
    """The number of halvings of the first interval: given, or the least that makes ``h 2^-g lambda_0 <= allowed``."""
    if value is not None:
        return int(value)
    ratio = h * initial_stiffness(problem) / allowed
    return int(min(30, max(0, np.ceil(np.log2(ratio))))) if ratio > 1 else 0


def _horizon_length(problem) -> float:
    """t_f for a fixed horizon; for a free one, its upper bound (the longest intervals); for waypoints, the longest phase."""
    if isinstance(problem, WaypointsProblem):
        return float(problem.duration_bounds[1])
    h = problem.horizon
    return float(h.final_time) if h.final_time is not None else float(h.bounds[1])


def _assemble(problem, method, variables: VariableBlocks, stages: list, fill) -> Transcription:
    """The NLP of a list of stages: constraints stacked stage by stage, interval by interval; cost terms summed."""
    w = variables.vector
    kind = problem.kind
    weights = np.array([0.0 if name == "running_unweighted" else 1.0 for name in TERM_NAMES[kind]])
    g_parts, term_sum, offset = [], 0, 0
    for st in stages:
        count = st.count
        R, T = st.fun.map(count)(st.columns(w), ca.DM(st.params))
        n_r = st.n_residuals
        st.rows = offset + np.arange(n_r * count, dtype=np.int64).reshape((n_r, count), order="F")
        offset += n_r * count
        if n_r:
            g_parts.append(ca.vec(R))
        term_sum = term_sum + ca.sum2(T)
    g = ca.vertcat(*g_parts) if g_parts else ca.MX(0, 1)
    total = ca.dot(ca.DM(weights), term_sum)
    nlp = {"x": w, "f": total, "g": g}
    names = TERM_NAMES[kind]
    outs = [total] + [term_sum[i] for i in range(len(names))]
    cost_terms = ca.Function("cost_terms", [w], outs, ["w"], ["total", *names])
    zeros = np.zeros(g.numel())
    time_block = "T" if isinstance(problem, WaypointsProblem) else "t_f"
    return Transcription(problem, method, nlp, variables, zeros, zeros.copy(), cost_terms, fill, stages, weights,
                         time_block=time_block, phases=_phases(problem))


# --------------------------------------------------------------------------- multiple shooting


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
    start_grading : int or None
        g: the first interval is integrated in ``g + 1`` geometrically graded
        pieces (``h 2^-g, h 2^-g, h 2^-(g-1), ..., h/2``; one control value),
        each a shooting interval of its own with ``substeps`` RK4 steps, to
        follow a stiff initial transient (agents that start very close).  None (default): the least g with ``lambda_0 dt <= 0.5`` for
        the first RK4 step dt and the initial stiffness lambda_0
        (:func:`initial_stiffness`), 0 for every problem without close agents.
    """

    intervals: int = 100
    substeps: int = 4
    integrator: str = "rk4"
    start_grading: int | None = None

    name = "multiple-shooting"

    def __post_init__(self):
        if int(self.intervals) < 1:
            raise ValueError(f"intervals = {self.intervals} must be >= 1")
        if int(self.substeps) < 1:
            raise ValueError(f"substeps = {self.substeps} must be >= 1")
        if self.integrator not in ("rk4", "cvodes"):
            raise ValueError(f"integrator {self.integrator!r}: use 'rk4' or 'cvodes'")
        if self.start_grading is not None and not 0 <= int(self.start_grading) <= 30:
            raise ValueError(f"start_grading = {self.start_grading} must be between 0 and 30 (or None: automatic)")

    def describe(self) -> dict:
        out = {"transcription": self.name, "intervals": int(self.intervals), "substeps": int(self.substeps), "integrator": self.integrator}
        if self.start_grading is not None:
            out["start_grading"] = int(self.start_grading)
        return out

    def with_intervals(self, intervals: int) -> "MultipleShooting":
        return MultipleShooting(int(intervals), self.substeps, self.integrator, self.start_grading)

    def grading(self, problem) -> int:
        """The resolved ``start_grading`` for ``problem``: the first RK4 step ``dt`` with ``lambda_0 dt <= 0.5``."""
        if self.integrator == "cvodes":
            return 0
        return _resolve_grading(self.start_grading, problem, _horizon_length(problem) / int(self.intervals) / int(self.substeps), 0.5)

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
            xk, dq = rk4_step(f, xk, kp, kc, dt, quadrature=l)
            q = q + dq
        return ca.Function("interval", [x, kp, kc, h], [xk, q], ["x", "kappa_p", "kappa_c", "h"], ["x_next", "q"])

    def stage_function(self, problem) -> ca.Function:
        """One interval (or one piece of a graded first interval) as a stage.

        ``(v, c) -> (x_next - x_{k+1}, terms)`` with ``v = [x_k, x_{k+1}, kappa_p, kappa_c, t_f]`` and ``c`` the
        piece's length as a fraction of ``h = t_f / K`` (1 for a whole interval); for a waypoints problem
        ``t_f`` is the duration T_p of the interval's phase.
        """
        model = problem.model
        nx, M, K = model.n_states, model.n_drivers, int(self.intervals)
        step = self.interval_function(problem)
        SYM = ca.MX if self.integrator == "cvodes" else ca.SX
        v, c = SYM.sym("v", 2 * nx + 2 * M + 1), SYM.sym("c", 1)
        x, x_next = v[:nx], v[nx : 2 * nx]
        kp, kc, tf = v[2 * nx : 2 * nx + M], v[2 * nx + M : 2 * nx + 2 * M], v[-1]
        h = c * tf / K
        xe, q = step(x, kp, kc, h)
        return ca.Function("interval", [v, c], [xe - x_next, _interval_terms(problem, q, kc, h)], ["v", "c"], ["r", "terms"])

    def transcribe(self, problem) -> Transcription:
        K, nx = int(self.intervals), problem.model.n_states
        n_int = _phases(problem) * K
        g = self.grading(problem)
        v = VariableBlocks()
        v.add("X", (nx, n_int + 1))
        v.blocks["X"].lower[:, 0] = problem.x0
        v.blocks["X"].upper[:, 0] = problem.x0
        if g > 0:
            v.add("X_start", (nx, g))  # states between the pieces of the graded first interval
        _control_blocks(problem, v, K)
        pos = _positions(v)
        starts, ends, control, fraction = _element_layout(pos, n_int, g)
        inputs = np.vstack([starts, ends, pos["kappa_p"][:, control], pos["kappa_c"][:, control], _time_inputs(problem, pos, control, K)])
        stages = [Stage("interval", self.stage_function(problem), inputs, fraction[None, :])]
        end = _end_stage(problem, pos, K)
        if end is not None:
            stages.append(end)
        piece_starts = np.cumsum(start_fractions(g))[:-1]

        def fill(states_at, grids):
            out = {"X": states_at(_joined(grids)).T}
            if g > 0:
                out["X_start"] = states_at((grids[0][1] - grids[0][0]) * piece_starts).T
            return out

        tr = _assemble(problem, self, v, stages, fill)
        tr.start_grading = g
        tr.extra_times = (lambda final_time: final_time / K * piece_starts) if g > 0 else None
        return tr


# --------------------------------------------------------------------------- collocation


def _collocation_points(degree: int, scheme: str) -> np.ndarray:
    return np.asarray(ca.collocation_points(degree, scheme))


def _second_order_split(model):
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
    form : {"first-order", "second-order"}
        "first-order" collocates the whole state, ``Z`` (n_x, d K);
        "second-order" (default) keeps only the velocities at the collocation points,
        ``Z`` (n_x / 2, d K) (x then y of each agent, drivers first), the
        positions there being the integral of the velocity polynomial.  Both
        give the same discrete solution.
    start_grading : int or None
        g: the first interval is split into ``g + 1`` geometrically graded
        collocation elements (``h 2^-g, h 2^-g, ..., h/2``; one control value),
        to resolve a stiff initial transient (agents that start very close).
        None (default): the least g with ``h 2^-g lambda_0 <= 1`` for the
        initial stiffness lambda_0 (:func:`initial_stiffness`); 0 for every
        problem without close agents.
    """

    intervals: int = 100
    degree: int = 3
    scheme: str = "radau"
    form: str = "second-order"
    start_grading: int | None = None

    name = "collocation"

    def __post_init__(self):
        if int(self.intervals) < 1:
            raise ValueError(f"intervals = {self.intervals} must be >= 1")
        if not 1 <= int(self.degree) <= 9:
            raise ValueError(f"degree = {self.degree} must be between 1 and 9")
        if self.scheme not in ("radau", "legendre"):
            raise ValueError(f"scheme {self.scheme!r}: use 'radau' or 'legendre'")
        if self.form not in ("first-order", "second-order"):
            raise ValueError(f"form {self.form!r}: use 'first-order' or 'second-order'")
        if self.start_grading is not None and not 0 <= int(self.start_grading) <= 30:
            raise ValueError(f"start_grading = {self.start_grading} must be between 0 and 30 (or None: automatic)")

    def describe(self) -> dict:
        out = {"transcription": self.name, "intervals": int(self.intervals), "degree": int(self.degree), "scheme": self.scheme}
        out["form"] = self.form
        if self.start_grading is not None:
            out["start_grading"] = int(self.start_grading)
        return out

    def with_intervals(self, intervals: int) -> "DirectCollocation":
        return DirectCollocation(int(intervals), self.degree, self.scheme, self.form, self.start_grading)

    def grading(self, problem) -> int:
        """The resolved ``start_grading`` for ``problem``."""
        return _resolve_grading(self.start_grading, problem, _horizon_length(problem) / int(self.intervals), 1.0)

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
        """``(x, Z, kappa_p, kappa_c, h) -> (defects, x_end, quadrature)`` on one interval.

        ``Z`` is (n_x, d) for the first-order form, (n_x / 2, d) velocities for the second-order form.
        """
        model = problem.model
        f = model.function()
        l = _quadrature_integrand(problem)
        d, nx = int(self.degree), model.n_states
        tau, C, D, B = self.coefficients()
        x, kp, kc = model.symbols()
        h = ca.SX.sym("h")
        if self.form == "second-order":
            Z = ca.SX.sym("Z", nx // 2, d)
            P = self._collocation_positions(model, x, Z, h)
            defects, x_end, q = self._second_order_interval(problem, x, Z, kp, kc, h, P)
        else:
            Z = ca.SX.sym("Z", nx, d)
            pts = [x] + [Z[:, j] for j in range(d)]
            defects, q = [], ca.DM.zeros(2)
            for j in range(1, d + 1):
                slope = sum(C[r, j] * pts[r] for r in range(d + 1))
                defects.append(slope - h * f(pts[j], kp, kc))
                q = q + B[j] * h * l(pts[j])
            x_end = sum(D[r] * pts[r] for r in range(d + 1))
            defects = ca.vertcat(*defects)
        return ca.Function(
            "interval", [x, Z, kp, kc, h], [defects, x_end, q], ["x", "Z", "kappa_p", "kappa_c", "h"], ["defects", "x_end", "q"]
        )

    def _collocation_positions(self, model, x, Z, h):
        """Second-order form: positions at the d collocation points, ``(n_x / 2, d)``.

        Velocities V_j at the collocation points are the variables; the position polynomial
        through p_k with these slopes gives P_j = p_k + h (A V)_j, A = inverse of C[1:, 1:]^T.
        (Positions as the variables give the same solution, but their velocities (C P)/h make
        the KKT system badly scaled on short elements.)
        """
        d = int(self.degree)
        C = self.coefficients()[1]
        pos, _ = _second_order_split(model)
        A = np.linalg.inv(C[1:, 1:].T)
        p = x[pos.tolist()]
        return ca.horzcat(*[p + h * sum(A[j, r] * Z[:, r] for r in range(d)) for j in range(d)])

    def _second_order_interval(self, problem, x, Z, kp, kc, h, P):
        """Defects, end state and quadrature of one interval, given the positions ``P`` at its collocation points."""
        model = problem.model
        f, l = model.function(), _quadrature_integrand(problem)
        d, nx = int(self.degree), model.n_states
        _, C, D, B = self.coefficients()
        pos, vel = _second_order_split(model)
        pos_l, vel_l = pos.tolist(), vel.tolist()
        pv = [x[vel_l]] + [Z[:, j] for j in range(d)]
        pp = [x[pos_l]] + [P[:, j] for j in range(d)]
        defects, q = [], ca.DM.zeros(2)
        for j in range(1, d + 1):
            xj = ca.SX.zeros(nx)
            xj[pos_l], xj[vel_l] = pp[j], pv[j]
            defects.append(sum(C[r, j] * pv[r] for r in range(d + 1)) - h * f(xj, kp, kc)[vel_l])
            q = q + B[j] * h * l(xj)
        x_end = ca.SX.zeros(nx)
        x_end[pos_l] = sum(D[r] * pp[r] for r in range(d + 1))
        x_end[vel_l] = sum(D[r] * pv[r] for r in range(d + 1))
        return ca.vertcat(*defects), x_end, q

    def stage_function(self, problem) -> ca.Function:
        """One interval (or one element of a graded first interval) as a stage.

        ``(v, c) -> ([defects; x_end - x_{k+1}], terms)`` with ``v = [x_k, vec(Z_k), x_{k+1}, kappa_p, kappa_c, t_f]``
        and ``c`` the element's length as a fraction of ``h = t_f / K`` (1 for a whole interval); for a
        waypoints problem ``t_f`` is the duration T_p of the interval's phase.
        """
        v, c, parts = self._stage_parts(problem)
        defects, x_end, q = self.interval_function(problem)(parts["x"], parts["Z"], parts["kp"], parts["kc"], parts["h"])
        return ca.Function("interval", [v, c], list(self._stage_outputs(problem, parts, defects, x_end, q)), ["v", "c"], ["r", "terms"])

    def stage_lift(self, problem):
        """Second-order form: the stage as ``(inner, aux)`` (see :class:`Stage`), the collocation positions lifted out."""
        v, c, parts = self._stage_parts(problem)
        aux = ca.Function("positions", [v, c], [ca.vec(self._collocation_positions(problem.model, parts["x"], parts["Z"], parts["h"]))], ["v", "c"], ["P"])
        P = ca.SX.sym("P", aux.size1_out(0))
        Pm = ca.reshape(P, problem.model.n_states // 2, int(self.degree))
        defects, x_end, q = self._second_order_interval(problem, parts["x"], parts["Z"], parts["kp"], parts["kc"], parts["h"], Pm)
        inner = ca.Function("interval_lifted", [v, P, c], list(self._stage_outputs(problem, parts, defects, x_end, q)), ["v", "P", "c"], ["r", "terms"])
        return inner, aux

    def _stage_parts(self, problem):
        model = problem.model
        nx, M, K, d = model.n_states, model.n_drivers, int(self.intervals), int(self.degree)
        rows = nx // 2 if self.form == "second-order" else nx
        nz = rows * d
        v, c = ca.SX.sym("v", 2 * nx + nz + 2 * M + 1), ca.SX.sym("c", 1)
        o = 2 * nx + nz
        parts = {"x": v[:nx], "Z": ca.reshape(v[nx : nx + nz], rows, d), "x_next": v[nx + nz : 2 * nx + nz],
                 "kp": v[o : o + M], "kc": v[o + M : o + 2 * M], "h": c * v[-1] / K}
        return v, c, parts

    @staticmethod
    def _stage_outputs(problem, parts, defects, x_end, q):
        """A stage's ``(r, terms)`` from its interval's defects, end state and quadrature."""
        return ca.vertcat(defects, x_end - parts["x_next"]), _interval_terms(problem, q, parts["kc"], parts["h"])

    def transcribe(self, problem) -> Transcription:
        K, d, nx = int(self.intervals), int(self.degree), problem.model.n_states
        n_int = _phases(problem) * K
        g = self.grading(problem)
        v = VariableBlocks()
        v.add("X", (nx, n_int + 1))
        v.blocks["X"].lower[:, 0] = problem.x0
        v.blocks["X"].upper[:, 0] = problem.x0
        second = self.form == "second-order"
        if second:
            _, vel_rows = _second_order_split(problem.model)
        rows = nx // 2 if second else nx
        v.add("Z", (rows, d * n_int))
        if g > 0:
            v.add("Z_start", (rows, d * g))  # collocation points of elements 1..g of the graded first interval
            v.add("X_start", (nx, g))  # states between its elements
        _control_blocks(problem, v, K)
        pos = _positions(v)

        def columns(block, count):  # (rows, d * count) -> (rows * d, count): vec of each element's d columns
            return block.reshape(block.shape[0], count, d).transpose(0, 2, 1).reshape(-1, count, order="F")

        Zcols = columns(pos["Z"], n_int)
        if g > 0:
            Zcols = np.hstack([Zcols[:, :1], columns(pos["Z_start"], g), Zcols[:, 1:]])
        starts, ends, control, fraction = _element_layout(pos, n_int, g)
        inputs = np.vstack([starts, Zcols, ends, pos["kappa_p"][:, control], pos["kappa_c"][:, control], _time_inputs(problem, pos, control, K)])
        lift = self.stage_lift(problem) if second else None
        stages = [Stage("interval", self.stage_function(problem), inputs, fraction[None, :], lift=lift)]
        end = _end_stage(problem, pos, K)
        if end is not None:
            stages.append(end)
        tau = self.coefficients()[0]
        fr = start_fractions(g)
        el_starts = np.concatenate([[0.0], np.cumsum(fr)[:-1]])

        def start_times(final_time):  # times inside the graded first interval, for the warm start
            h = final_time / K
            return np.concatenate([h * (el_starts[e] + fr[e] * tau[1:]) for e in range(g + 1)] + [h * el_starts[1:]])

        def fill(states_at, grids):
            times = np.concatenate([grid[k] + (grid[1] - grid[0]) * tau[1:] for grid in grids for k in range(K)])
            h = grids[0][1] - grids[0][0]  # the first phase's intervals (the graded first interval is its first)
            if g > 0:  # the first interval's first element
                times[:d] = h * fr[0] * tau[1:]
            colloc = states_at(times).T
            out = {"X": states_at(_joined(grids)).T, "Z": colloc[vel_rows] if second else colloc}
            if g > 0:
                zs = states_at(np.concatenate([h * (el_starts[e] + fr[e] * tau[1:]) for e in range(1, g + 1)])).T
                out["Z_start"] = zs[vel_rows] if second else zs
                out["X_start"] = states_at(h * el_starts[1:]).T
            return out

        tr = _assemble(problem, self, v, stages, fill)
        tr.start_grading = g
        tr.extra_times = start_times if g > 0 else None
        return tr


METHODS = {"multiple-shooting": MultipleShooting, "collocation": DirectCollocation}

"""The transcription framework: an NLP as a sum of stages, with named blocks of variables.

A method (:mod:`ocp.methods`) transcribes a problem into a :class:`Transcription`. Both methods use K
intervals of equal length ``h = t_f / K`` in physical time (``t_f`` a decision variable when the
horizon is free: the time-scaling of the paper, ``t = t_f s`` with ``s`` in [0, 1]) and
piecewise-constant controls, one value per interval and driver.  A waypoints problem has P phases of K
intervals each, phase p's of length ``T_p / K`` (the durations ``T = (T_1, ..., T_P)`` are the time
variables, ``method.intervals`` counts per phase), and a waypoint cost at every phase end.

Every NLP is a sum of *stages*: one small function per interval (or one for the terminal cost), mapped
over the K intervals, each reading its own slice of the NLP vector (:class:`Stage`).  Its constraints are
stacked and its cost terms summed.  :mod:`ocp.derivatives` differentiates one stage symbolically and
assembles the sparse Jacobian and Hessian of the whole NLP from the K mapped copies, which is what makes
large herds affordable.  The cost terms of every stage are the problem's pricing (:mod:`ocp.costs`): an
interval integrates its integrand by the method's quadrature, the end stage adds its terminal or
phase-end terms.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from models import PiecewiseSchedule, simulate

from ..constraints import Constraints, path_function, terminal_function
from ..costs import pricing
from ..variables import VariableBlocks

__all__ = ["Stage", "Transcription", "joined", "phases", "control_blocks", "positions", "time_inputs", "end_stage", "assemble",
           "interval_rows", "column_times"]


@dataclass
class Stage:
    """One block of the NLP, repeated ``count`` times (once per interval, or once).

    Attributes
    ----------
    name : str
    fun : casadi.Function
        ``(v, c) -> (r, terms)``: ``v`` the stage's own variables (a column),
        ``c`` constant data of the column (e.g. the length of a collocation
        element as a fraction of h), ``r`` its constraint residuals (its first
        ``n_equalities`` rows ``r = 0``, the rest the user's inequality
        constraints ``r <= 0``, :mod:`ocp.constraints`), ``terms`` its contribution
        to each cost term (``ocp.costs.pricing(problem).names``).  SX where possible.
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
    n_equalities: int | None = None  # None: every residual is an equality
    constraints: object = None  # the ocp.constraints.Constraints of the inequality rows, repeated per constraint point
    points: int = 1  # constraint points per column (each with the rows of ``constraints``)
    times: np.ndarray | None = None  # (count,) each column's start time on a fixed horizon (None: free)
    intervals: np.ndarray | None = None  # (count,) the control interval each column belongs to (interval stages)

    @property
    def count(self) -> int:
        return int(self.inputs.shape[1])

    @property
    def n_inequalities(self) -> int:
        return self.n_residuals - (self.n_residuals if self.n_equalities is None else self.n_equalities)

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
    term_weights : (n_terms,) weight of each term of ``ocp.costs.pricing(problem).names`` in J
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
    point_spacing: float = 1.0  # the largest gap between consecutive path-constraint points, as a fraction of an interval

    def constraint_rows(self) -> dict:
        """``{term name: the NLP's constraint rows of that term}`` for the user's hard constraints (:mod:`ocp.terms`)."""
        out: dict = {}
        for st in self.stages:
            if st.constraints is None:
                continue
            base, per = st.n_equalities, st.constraints.size
            for term, rows in st.constraints.blocks:
                local = np.concatenate([base + p * per + np.arange(per)[rows] for p in range(st.points)])
                out.setdefault(term.name, []).append(st.rows[local].ravel(order="F"))
        return {name: np.concatenate(parts) for name, parts in out.items()}

    def set_margins(self, margins: dict) -> None:
        """The back-off of each hard path constraint (``{term name: margin}``): its rows become ``g <= -margin``."""
        for name, rows in self.constraint_rows().items():
            if name in margins:
                finite = np.isfinite(self.ubg[rows])  # rows not imposed (before a constraint's start) stay free
                self.ubg[rows[finite]] = -float(margins[name])

    @property
    def kind(self) -> str:
        return self.problem.kind

    @property
    def term_names(self) -> tuple:
        return pricing(self.problem).names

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
        return joined(self.phase_grids(durations))

    def initial_guess(self, durations, kappa_p: np.ndarray, kappa_c: np.ndarray, guide=None) -> np.ndarray:
        """NLP vector for piecewise-constant controls (M, P K) and the time variables (t_f, or the P phase
        durations): states by simulating the controls, then ``guide(times, states) -> states`` when given (a warm
        start that moves the guess's states, e.g. out of an obstacle)."""
        model = self.problem.model
        durations = np.atleast_1d(np.asarray(durations, float)).ravel()
        grids = self.phase_grids(durations)
        grid = joined(grids)
        schedule = PiecewiseSchedule(grid, kappa_p, kappa_c)
        times = np.concatenate([g[0] + self.method.state_times(T) for g, T in zip(grids, durations)])
        if self.extra_times is not None:
            times = np.concatenate([times, self.extra_times(durations[0])])
        traj = simulate(model, self.problem.x0, schedule, float(grid[-1]), times=np.unique(np.concatenate([times, grid])))

        def states_at(ts):
            ts = np.ravel(ts)
            idx = np.clip(np.searchsorted(traj.times, ts - 1e-9), 0, len(traj.times) - 1)
            return traj.states[idx] if guide is None else guide(ts, traj.states[idx])

        values = {"kappa_p": kappa_p, "kappa_c": kappa_c, self.time_block: durations.reshape(self.variables.shape(self.time_block))}
        values.update(self.fill_states(states_at, grids))
        return self.variables.pack(values)


def joined(grids) -> np.ndarray:
    """The node times of consecutive phase grids (each phase's end is the next one's start)."""
    return np.concatenate([g[:-1] for g in grids] + [grids[-1][-1:]])



# --------------------------------------------------------------------------- building blocks


def phases(problem) -> int:
    """P: one phase per waypoint, else 1."""
    return problem.phases if problem.kind == "waypoints" else 1


def control_blocks(problem, variables: VariableBlocks, K: int):
    """The controls of the ``P K`` intervals (K per phase) and the time variables: ``t_f``, or the phase durations ``T``."""
    M, n = problem.model.n_drivers, phases(problem) * K
    kp = variables.add("kappa_p", (M, n), *problem.controls.pursuit)
    kc = variables.add("kappa_c", (M, n), *problem.controls.circumvention)
    if problem.kind == "waypoints":
        tf = variables.add("T", (1, problem.phases), *problem.duration_bounds)
    elif problem.kind == "guidance" and problem.horizon.free:
        tf = variables.add("t_f", (1, 1), *problem.horizon.bounds)
    else:
        t = problem.horizon.final_time
        tf = variables.add("t_f", (1, 1), t, t)
    return kp, kc, tf


def positions(variables: VariableBlocks) -> dict:
    """Each block's entries' positions in the NLP vector (int arrays of the block's shape)."""
    n = variables.vector.numel()
    return {name: np.rint(block).astype(np.int64) for name, block in variables.unpack(np.arange(n, dtype=float)).items()}


def time_inputs(problem, pos, control, K) -> np.ndarray:
    """The last input of each interval column: t_f, or the duration T_p of the column's phase (its control interval // K)."""
    block = pos["T"] if problem.kind == "waypoints" else pos["t_f"]
    return block[0, np.asarray(control) // K][None, :]


def end_stage(problem, pos, K) -> list:
    """The stages at the end: the terms of every phase end (waypoints: ``(X[:, p K], T_p)`` mapped over the P phases,
    the phase's waypoint as its constant data), and at t_f the terminal terms and the hard terminal constraints
    (guidance: ``(X[:, K], t_f)``; a waypoints problem ``(X[:, P K], T_1 .. T_P)``); none for a problem that prices no end."""
    price, constraints = pricing(problem), terminal_function(problem)
    model = problem.model
    xf = ca.SX.sym("x_f", model.n_states)
    out = []
    if price.phase_end is not None:
        Tp, wp = ca.SX.sym("T_p"), ca.SX.sym("w_p", 2)
        fun = ca.Function("waypoint", [ca.vertcat(xf, Tp), wp], [ca.SX(0, 1), price.phase_end(xf, Tp, wp)], ["v", "c"], ["r", "terms"])
        inputs = np.vstack([pos["X"][:, K::K], pos["T"]])
        out.append(Stage("waypoint", fun, inputs, np.asarray(problem.waypoints, float).T.copy()))
    if price.terminal is None and constraints is None:
        return out
    times = pos["T"].ravel() if problem.kind == "waypoints" else pos["t_f"].ravel()
    T = ca.SX.sym("T", times.size)
    r = ca.SX(0, 1) if constraints is None else constraints.fun(xf)
    terms = price.terminal(xf, ca.sum1(T)) if price.terminal is not None else ca.SX.zeros(len(price.names))
    fun = ca.Function("terminal", [ca.vertcat(xf, T), ca.SX.sym("c", 0)], [r, terms], ["v", "c"], ["r", "terms"])
    inputs = np.concatenate([pos["X"][:, -1], times])[:, None]
    out.append(Stage("terminal", fun, inputs, np.zeros((0, 1)), n_equalities=0 if constraints is not None else None, constraints=constraints))
    return out


def assemble(problem, method, variables: VariableBlocks, stages: list, fill) -> Transcription:
    """The NLP of a list of stages: constraints stacked stage by stage, interval by interval; cost terms summed.

    Equality rows are ``0 <= r <= 0``; a stage's inequality rows ``-inf <= r <= 0`` (the back-off is set after the warm
    start, :meth:`Transcription.set_margins`), and free where a path constraint does not hold yet (before its ``start``)."""
    w = variables.vector
    price = pricing(problem)
    weights = price.weights
    g_parts, term_sum, offset, lower, upper = [], 0, 0, [], []
    for st in stages:
        count = st.count
        R, T = st.fun.map(count)(st.columns(w), ca.DM(st.params))
        n_r = st.n_residuals
        st.rows = offset + np.arange(n_r * count, dtype=np.int64).reshape((n_r, count), order="F")
        offset += n_r * count
        if n_r:
            g_parts.append(ca.vec(R))
        lo, hi = np.zeros((n_r, count)), np.zeros((n_r, count))
        if st.n_inequalities:
            lo[st.n_equalities:] = -np.inf
            _free_before_start(st, hi)
        lower.append(lo.ravel(order="F")), upper.append(hi.ravel(order="F"))
        term_sum = term_sum + ca.sum2(T)
    g = ca.vertcat(*g_parts) if g_parts else ca.MX(0, 1)
    total = ca.dot(ca.DM(weights), term_sum)
    nlp = {"x": w, "f": total, "g": g}
    names = price.names
    outs = [total] + [term_sum[i] for i in range(len(names))]
    cost_terms = ca.Function("cost_terms", [w], outs, ["w"], ["total", *names])
    time_block = "T" if problem.kind == "waypoints" else "t_f"
    return Transcription(problem, method, nlp, variables, np.concatenate(lower) if lower else np.zeros(0),
                         np.concatenate(upper) if upper else np.zeros(0), cost_terms, fill, stages, weights,
                         time_block=time_block, phases=phases(problem))


def _free_before_start(st: Stage, upper: np.ndarray) -> None:
    """Rows of a path constraint whose columns end before its ``start`` are not imposed (upper bound +inf)."""
    if st.times is None:
        return
    per = st.constraints.size
    for term, rows in st.constraints.blocks:
        if term.kind != "path" or term.start <= 0:
            continue
        early = np.flatnonzero(np.asarray(st.times, float) < term.start - 1e-12)
        for p in range(st.points):
            upper[np.ix_(st.n_equalities + p * per + np.arange(per)[rows], early)] = np.inf


def interval_rows(problem) -> "Constraints | None":
    """The hard path constraints the interval stages impose at their constraint points (None: none)."""
    return path_function(problem)


def column_times(problem, method, starts_fraction: np.ndarray) -> np.ndarray | None:
    """Each interval column's start time, on a fixed horizon (``starts_fraction``: in intervals from 0); None when t_f is free."""
    if problem.kind == "waypoints" or problem.horizon.free:
        return None
    return np.asarray(starts_fraction, float) * problem.horizon.final_time / int(method.intervals)

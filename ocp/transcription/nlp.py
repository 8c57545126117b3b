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

from ..costs import pricing
from ..variables import VariableBlocks

__all__ = ["Stage", "Transcription", "joined", "phases", "control_blocks", "positions", "time_inputs", "end_stage", "assemble"]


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
        ``terms`` its contribution to each cost term (``ocp.costs.pricing(problem).names``).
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

    def initial_guess(self, durations, kappa_p: np.ndarray, kappa_c: np.ndarray) -> np.ndarray:
        """NLP vector for piecewise-constant controls (M, P K) and the time variables (t_f, or the P phase
        durations): states by simulating the controls."""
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
            return traj.states[idx]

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


def end_stage(problem, pos, K) -> Stage | None:
    """The terms at the end of the horizon (guidance: ``(X[:, K], t_f)``) or of every phase (waypoints:
    ``(X[:, p K], T_p)`` mapped over the P phases, the phase's waypoint as its constant data); None when the
    problem prices no end (stabilisation)."""
    price = pricing(problem)
    model = problem.model
    xf, tf = ca.SX.sym("x_f", model.n_states), ca.SX.sym("t_f")
    if price.phase_end is not None:
        wp = ca.SX.sym("w_p", 2)
        fun = ca.Function("waypoint", [ca.vertcat(xf, tf), wp], [ca.SX(0, 1), price.phase_end(xf, tf, wp)], ["v", "c"], ["r", "terms"])
        inputs = np.vstack([pos["X"][:, K::K], pos["T"]])
        return Stage("waypoint", fun, inputs, np.asarray(problem.waypoints, float).T.copy())
    if price.terminal is None:
        return None
    fun = ca.Function("terminal", [ca.vertcat(xf, tf), ca.SX.sym("c", 0)], [ca.SX(0, 1), price.terminal(xf, tf)], ["v", "c"], ["r", "terms"])
    inputs = np.concatenate([pos["X"][:, K], pos["t_f"].ravel()])[:, None]
    return Stage("terminal", fun, inputs, np.zeros((0, 1)))


def assemble(problem, method, variables: VariableBlocks, stages: list, fill) -> Transcription:
    """The NLP of a list of stages: constraints stacked stage by stage, interval by interval; cost terms summed."""
    w = variables.vector
    price = pricing(problem)
    weights = price.weights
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
    names = price.names
    outs = [total] + [term_sum[i] for i in range(len(names))]
    cost_terms = ca.Function("cost_terms", [w], outs, ["w"], ["total", *names])
    zeros = np.zeros(g.numel())
    time_block = "T" if problem.kind == "waypoints" else "t_f"
    return Transcription(problem, method, nlp, variables, zeros, zeros.copy(), cost_terms, fill, stages, weights,
                         time_block=time_block, phases=phases(problem))

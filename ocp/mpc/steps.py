"""The NLP an MPC step solves, built once and re-bounded each step: over a transcription's variables or in the reduced space.

Both give the controller (:mod:`.controller`) the same four calls: ``plan_of(w, start)`` (a solution as a
:class:`Plan`), ``guess(plan, t, horizon, measured)`` (the previous plan shifted), ``bounds(measured, t_bounds)``
and ``solve(w0, lbx, ubx) -> (w, status, iterations)``.

* :class:`TranscribedSteps` (collocation, multiple shooting): the initial state is the bounds of the first node's
  states and t_f the bounds of its variable, so one IPOPT solver serves every step; the world's rows are relaxed
  on the first interval to what the measured state has.
* :class:`ReducedSteps` (single shooting, :mod:`ocp.reduced`): the unknowns are the controls (and t_f) alone; each
  step points the evaluator at the measured state (the compiled evaluator takes it as data: nothing is rebuilt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.trajectory import hermite

from .. import blas
from ..constraints import path_function
from ..engine import build_solver
from ..transcription.nlp import positions
from .options import REDUCED_STEP_MEMORY, REDUCED_STEP_TOL

__all__ = ["Plan", "TranscribedSteps", "ReducedSteps"]


@dataclass
class Plan:
    """A solved (or shifted) plan in absolute time: node times (K + 1,), states (K + 1, n_x), controls (K, M)."""

    times: np.ndarray
    states: np.ndarray
    kappa_p: np.ndarray
    kappa_c: np.ndarray
    slopes0: np.ndarray  # state derivative at each interval's start (K, n_x), under its controls
    slopes1: np.ndarray  # ... and at its end

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def rows(self, ts) -> np.ndarray:
        """The interval each absolute time lies in (clipped to the plan: held before and after)."""
        return np.clip(np.searchsorted(self.times, ts, side="right") - 1, 0, len(self.kappa_p) - 1)

    def controls(self, a: float, b: float):
        """``(breaks, kappa_p, kappa_c)``: the plan's pieces over the absolute time span [a, b] (its last control held beyond its end)."""
        inner = self.times[(self.times > a + 1e-12) & (self.times < b - 1e-12)]
        breaks = np.concatenate([[a], inner, [b]])
        k = self.rows(breaks[:-1])
        return breaks, self.kappa_p[k], self.kappa_c[k]

    def states_at(self, ts) -> np.ndarray:
        """(n, n_x) states at absolute times: cubic Hermite in each interval; the end state held beyond the plan."""
        ts = np.clip(np.asarray(ts, float).ravel(), self.times[0], self.times[-1])
        k = self.rows(ts)
        h = self.times[k + 1] - self.times[k]
        s = (ts - self.times[k])[:, None]
        return hermite(self.states[k], self.states[k + 1], self.slopes0[k], self.slopes1[k], h[:, None], s)


def _plan(times, X, kp, kc, f) -> Plan:
    """A plan from its node states and controls, with the model's slopes at each interval's ends (for the Hermite states)."""
    fm = f.map(len(kp))
    s0 = np.asarray(fm(X[:-1].T, kp.T, kc.T)).T
    s1 = np.asarray(fm(X[1:].T, kp.T, kc.T)).T
    return Plan(times, X, kp, kc, s0, s1)


def _shifted_controls(plan: Plan, t: float, grid) -> tuple[np.ndarray, np.ndarray]:
    """The previous plan's controls read at the midpoints of the new intervals (``grid`` relative to ``t``): (K, M) each."""
    k = plan.rows(t + 0.5 * (grid[:-1] + grid[1:]))
    return plan.kappa_p[k], plan.kappa_c[k]


class TranscribedSteps:
    """A step over a transcription's NLP (collocation or multiple shooting)."""

    def __init__(self, planned, method, solver, ipopt_defaults: dict, verify_tolerance: float):
        self.tr = tr = method.transcribe(planned)
        self.pos = positions(tr.variables)
        if "X" not in self.pos:  # the initial state must be the bounds of a variable, for one NLP to serve every step
            raise ValueError(f"mpc needs a transcription whose node states are NLP variables (collocation or multiple shooting), not {method.name}")
        self.solver = build_solver(tr, solver, ipopt_defaults)
        # No back-off in the steps: the loop re-plans from each measurement, so a plan's dip between its constraint points lasts one
        # step at most, while a back-off the measured state already sits in would leave no feasible step (measured: fig7 with the pond).
        self.ubg = tr.ubg.copy()
        self.path = path_function(planned)
        self.f = planned.model.function()
        self.n_drivers = planned.model.n_drivers
        self.allowance = float(verify_tolerance)

    def plan_of(self, w, start: float) -> Plan:
        tr = self.tr
        blocks = tr.variables.unpack(w)
        times = start + tr.node_times(tr.durations(w))
        X = np.asarray(blocks["X"], float).T
        return _plan(times, X, np.asarray(blocks["kappa_p"], float).T, np.asarray(blocks["kappa_c"], float).T, self.f)

    def guess(self, plan: Plan, t: float, horizon: float, measured) -> np.ndarray:
        """Controls shifted; states (nodes and collocation points, through the transcription's ``fill_states``) by the plan's
        Hermite interpolation plus the measured state's gap to it, fading linearly to zero over the horizon."""
        tr = self.tr
        grids = tr.phase_grids(horizon)
        kp, kc = _shifted_controls(plan, t, grids[0])
        gap = np.asarray(measured, float) - plan.states_at([t])[0]

        def states_at(ts):
            ts = np.ravel(ts)
            fade = np.clip(1.0 - ts / horizon, 0.0, 1.0)[:, None]
            return plan.states_at(t + ts) + fade * gap

        values = {"kappa_p": kp.T, "kappa_c": kc.T, tr.time_block: np.reshape(horizon, tr.variables.shape(tr.time_block))}
        values.update(tr.fill_states(states_at, grids))
        return tr.variables.pack(values)

    def bounds(self, measured, t_bounds):
        """The step's variable bounds (the measured state, t_f's range) and constraint bounds: on the first interval a
        constraint is relaxed to what the measured state has (a plant's mismatch may have carried it past one) plus the
        verify tolerance, so the step stays feasible and steers back out (a row it cannot yet meet would make IPOPT fail)."""
        lbx, ubx = self.tr.variables.lower.copy(), self.tr.variables.upper.copy()
        first = self.pos["X"][:, 0]
        lbx[first] = ubx[first] = measured
        tf = self.pos[self.tr.time_block].ravel()
        lbx[tf], ubx[tf] = t_bounds
        self.tr.ubg[:] = self.ubg
        if self.path is not None:
            # The next instants are the measured state's: an agent heading into a constraint at its edge cannot turn at once
            # (the drivers act through two integrations), so the first interval may dip by what the plant is judged with.
            allowance, M = self.allowance, self.n_drivers
            g = np.asarray(self.path.fun(measured, np.zeros(M), np.zeros(M)), float).ravel()  # the controls do not enter a world's rows
            for stage in self.tr.stages:
                if stage.constraints is None or stage.intervals is None:
                    continue
                cols = np.flatnonzero(np.asarray(stage.intervals) == 0)
                per = stage.constraints.size
                for p in range(stage.points):
                    rows = stage.rows[stage.n_equalities + p * per + np.arange(per)][:, cols]
                    self.tr.ubg[rows] = np.maximum(self.tr.ubg[rows], np.maximum(g, 0.0)[:, None] + allowance)
        return lbx, ubx

    def solve(self, w0, lbx, ubx):
        with blas.solve_threads():
            result = self.solver(x0=w0, lbx=lbx, ubx=ubx, lbg=self.tr.lbg, ubg=self.tr.ubg)
        stats = self.solver.stats()
        return np.asarray(result["x"]).ravel(), str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1))


class ReducedSteps:
    """A step in the reduced space: one L-BFGS IPOPT solver over the controls (and t_f) of ``planned``'s discretisation,
    its objective pointed at each step's measured state (:meth:`ocp.reduced._Objective.set_start`), solved to
    :data:`ocp.mpc.options.REDUCED_STEP_TOL` unless ``solver.tol`` is looser, with at most
    :data:`ocp.mpc.options.REDUCED_STEP_MEMORY` L-BFGS pairs."""

    def __init__(self, planned, method, solver, ipopt_defaults: dict, verify_tolerance: float):
        import casadi as ca

        from ..reduced import _bounds, _evaluator, _Objective, _Value, ipopt_options

        from dataclasses import replace

        method = replace(method, memory=min(int(method.memory), REDUCED_STEP_MEMORY))
        M, K = planned.model.n_drivers, int(method.intervals)
        self.guidance = planned.kind == "guidance"
        self.lower, self.upper = _bounds(planned, M, K)
        n = self.lower.size
        opts, _ = ipopt_options(solver, method, n)
        opts |= {f"ipopt.{k}": v for k, v in ipopt_defaults.items() if f"ipopt.{k}" not in opts}
        opts["ipopt.tol"] = max(float(solver.tol), REDUCED_STEP_TOL)
        self.objective = _Objective(_evaluator(planned, method, int(method.substeps), int(method.start_grading)), (2 * M, K))
        self._value = _Value(self.objective, n)  # kept alive with the solver
        w = ca.MX.sym("w", n)
        self.solver = ca.nlpsol("gbr_mpc_step", "ipopt", {"x": w, "f": self._value(w)}, opts)
        self.f = planned.model.function()
        self.method, self.M, self.K = method, M, K
        self.fixed_horizon = None if self.guidance else float(planned.final_time)

    def plan_of(self, w, start: float) -> Plan:
        U, tf = self.objective.split(np.asarray(w, float).ravel())  # within the bounds it was solved in (solve clips to them)
        X, _ = self.objective.ev.rollout(U, tf)
        horizon = tf if self.guidance else self.objective.ev.problem.final_time
        times = start + self.method.state_times(horizon)
        return _plan(times, X, U[: self.M].T, U[self.M:].T, self.f)

    def guess(self, plan: Plan, t: float, horizon: float, measured) -> np.ndarray:
        """The previous plan's controls shifted (the states follow from them and the measured state)."""
        kp, kc = _shifted_controls(plan, t, self.method.state_times(horizon))
        U = np.vstack([kp.T, kc.T]).ravel(order="F")
        U = np.clip(U, self.lower[: U.size], self.upper[: U.size])
        return np.concatenate([U] + ([[horizon]] if self.guidance else []))

    def bounds(self, measured, t_bounds):
        """The controls' bounds and t_f's range; the objective rolls out from the measured state (a fixed horizon: over t_f)."""
        self.objective.set_start(measured, None if self.guidance else t_bounds[0])
        lbx, ubx = self.lower.copy(), self.upper.copy()
        if self.guidance:
            lbx[-1], ubx[-1] = t_bounds
        return lbx, ubx

    def solve(self, w0, lbx, ubx):
        with blas.solve_threads():
            result = self.solver(x0=w0, lbx=lbx, ubx=ubx)
        stats = self.solver.stats()
        return np.clip(np.asarray(result["x"]).ravel(), lbx, ubx), str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1))

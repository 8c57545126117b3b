"""Forward simulation of the herding model under a control schedule.

The adaptive integrator is CasADi's CVODES.  It is restarted at every output
time and every switching time of the schedule, so no step straddles a jump of
the controls; with the default tolerances (``rtol = atol = 1e-10``) final
positions are right to about 1e-8 over the paper's horizons (checked in the
tests against a ten times tighter run).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .herding import HerdingModel
from .schedules import Schedule, Segment
from .trajectory import Trajectory

__all__ = ["simulate", "simulate_intervals", "advance", "Simulator", "SimulationError", "DEFAULT_RTOL", "DEFAULT_ATOL"]

DEFAULT_RTOL = 1e-10
DEFAULT_ATOL = 1e-10
# Switching times of a hysteresis law are located to this many time units.
EVENT_TOL = 1e-10


class SimulationError(RuntimeError):
    """The integrator failed (typically agents collided, where f_e is singular)."""


@dataclass
class _Step:
    fun: ca.Function
    n_params: int


class Simulator:
    """Integrators for one model, built once and reused.

    Each integrator advances the state over a step of length ``h`` given as a
    parameter (time scaled to [0, 1]), and carries the running cost
    ``(1/M) sum_j kappa_c_j^2`` as a quadrature.
    """

    def __init__(self, model: HerdingModel, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, max_steps: int = 200000):
        self._model = weakref.ref(model)
        self.options = {"reltol": float(rtol), "abstol": float(atol), "max_num_steps": int(max_steps)}
        self._constant = None
        self._feedback: dict[tuple[object, int], _Step] = {}

    @property
    def model(self) -> HerdingModel:
        # A weak reference, so the per-model cache below does not keep models alive.
        return self._model()

    def _integrator(self, name, x, p, kp, kc):
        h = p[0]
        f = self.model.rhs(x, kp, kc)
        q = ca.sumsqr(kc) / self.model.n_drivers
        dae = {"x": x, "p": p, "ode": h * f, "quad": h * q}
        return ca.integrator(name, "cvodes", dae, 0.0, 1.0, self.options)

    def constant_step(self) -> ca.Function:
        if self._constant is None:
            x, kp, kc = self.model.symbols()
            p = ca.vertcat(ca.SX.sym("h"), kp, kc)
            self._constant = self._integrator("step_constant", x, p, kp, kc)
        return self._constant

    def feedback_step(self, law, mode: int) -> ca.Function:
        # Keyed on the law itself (laws are frozen and hashable), not its id: an id
        # can be reused by a new law once the old one is collected.
        key = (law, mode)
        if key not in self._feedback:
            x = ca.SX.sym("x", self.model.n_states)
            kp, kc = law.controls(self.model, x, mode)
            p = ca.SX.sym("h")
            self._feedback[key] = _Step(self._integrator(f"step_feedback{mode}", x, p, kp, kc), 1)
        return self._feedback[key].fun

    def feedback_controls(self, law, mode: int) -> ca.Function:
        x = ca.SX.sym("x", self.model.n_states)
        kp, kc = law.controls(self.model, x, mode)
        return ca.Function("controls", [x], [ca.vec(kp), ca.vec(kc)])

    def switch_function(self, law, mode: int):
        x = ca.SX.sym("x", self.model.n_states)
        g = law.switch_function(self.model, x, mode)
        return None if g is None else ca.Function("switch", [x], [g])

    def _advance(self, step, x, h, params):
        if h <= 0:
            return x, 0.0
        try:
            out = step(x0=x, p=np.concatenate([[h], params]))
        except RuntimeError as exc:
            raise SimulationError(f"integrator failed: {exc}") from None
        xf = np.asarray(out["xf"]).ravel()
        if not np.all(np.isfinite(xf)):
            raise SimulationError("the state became non-finite (agents collided?)")
        return xf, float(out["qf"])

    def run(self, x0, schedule: Schedule, t_final: float, times=None, samples: int = 1001) -> Trajectory:
        """Simulate from ``x0`` over ``[0, t_final]``; see :func:`simulate`."""
        model = self.model
        x0 = np.asarray(x0, dtype=float).ravel()
        if x0.shape != (model.n_states,):
            raise ValueError(f"initial state must have {model.n_states} entries, got {x0.size}")
        if not np.isfinite(t_final) or t_final <= 0:
            raise ValueError(f"final time must be a finite number > 0 (got {t_final})")
        segments = schedule.segments(model.n_drivers, float(t_final))
        grid = np.linspace(0.0, t_final, int(samples)) if times is None else np.asarray(times, dtype=float)
        if grid.ndim != 1 or np.any(np.diff(grid) < 0) or grid[0] < 0 or grid[-1] > t_final * (1 + 1e-12):
            raise ValueError("sample times must be increasing and lie in [0, t_final]")
        cuts = [s.t_start for s in segments] + [float(t_final)]
        out_times = np.unique(np.concatenate([grid, cuts, [0.0]]))
        out_times = out_times[(out_times >= 0) & (out_times <= t_final)]

        rows_t, rows_x, rows_kp, rows_kc, rows_q, events = [], [], [], [], [], []
        x, q = x0.copy(), 0.0
        for seg in segments:
            inside = out_times[(out_times >= seg.t_start) & (out_times < seg.t_end)]
            stops = np.append(inside, seg.t_end)
            if seg.law is None:
                x, q = self._run_constant(seg, x, q, stops, rows_t, rows_x, rows_kp, rows_kc, rows_q)
            else:
                x, q = self._run_feedback(seg, x, q, stops, rows_t, rows_x, rows_kp, rows_kc, rows_q, events)
        # Last row: the final state, with the last interval's controls repeated.
        rows_t.append(float(t_final)), rows_x.append(x), rows_q.append(q)
        rows_kp.append(rows_kp[-1]), rows_kc.append(rows_kc[-1])

        def resample(new_times):
            return self.run(x0, schedule, t_final, times=new_times)

        return Trajectory(
            times=np.asarray(rows_t),
            states=np.vstack(rows_x),
            kappa_p=np.vstack(rows_kp),
            kappa_c=np.vstack(rows_kc),
            model=model,
            resample_fn=resample,
            events=events,
            running_integral=np.asarray(rows_q),
        )

    def _run_constant(self, seg: Segment, x, q, stops, rows_t, rows_x, rows_kp, rows_kc, rows_q):
        step = self.constant_step()
        params = np.concatenate([seg.kappa_p, seg.kappa_c])
        for a, b in zip(stops[:-1], stops[1:]):
            rows_t.append(float(a)), rows_x.append(x), rows_kp.append(seg.kappa_p), rows_kc.append(seg.kappa_c), rows_q.append(q)
            x, dq = self._advance(step, x, b - a, params)
            q += dq
        return x, q

    def _run_feedback(self, seg: Segment, x, q, stops, rows_t, rows_x, rows_kp, rows_kc, rows_q, events):
        law = seg.law
        mode = law.initial_mode(self.model, x)
        controls = {m: self.feedback_controls(law, m) for m in range(law.n_modes)}
        switches = {m: self.switch_function(law, m) for m in range(law.n_modes)}

        def record(t, x, q):
            kp, kc = controls[mode](x)
            rows_t.append(float(t)), rows_x.append(x), rows_q.append(q)
            rows_kp.append(np.asarray(kp).ravel()), rows_kc.append(np.asarray(kc).ravel())

        for a, b in zip(stops[:-1], stops[1:]):
            record(a, x, q)
            t = a
            while t < b:
                step = self.feedback_step(law, mode)
                x_new, dq = self._advance(step, x, b - t, [])
                g = switches[mode]
                if g is None or float(g(x_new)) <= 0:
                    x, q, t = x_new, q + dq, b
                    continue
                # The switch function crossed zero inside (t, b): bisect for the crossing.
                lo, hi = 0.0, b - t
                while hi - lo > EVENT_TOL:
                    mid = 0.5 * (lo + hi)
                    x_mid, _ = self._advance(step, x, mid, [])
                    if float(g(x_mid)) > 0:
                        hi = mid
                    else:
                        lo = mid
                x, dq = self._advance(step, x, hi, [])
                q, t = q + dq, t + hi
                mode = law.next_mode(mode)
                events.append((t, mode))
                if t < b:
                    record(t, x, q)
        return x, q


# One simulator per live model: building CVODES integrators costs milliseconds.
_SIMULATORS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _simulator(model, rtol, atol) -> Simulator:
    try:
        per_model = _SIMULATORS.setdefault(model, {})
    except TypeError:  # unhashable model: no cache
        return Simulator(model, rtol, atol)
    key = (rtol, atol)
    if key not in per_model:
        per_model[key] = Simulator(model, rtol, atol)
    return per_model[key]


def simulate(
    model: HerdingModel,
    x0,
    schedule: Schedule,
    t_final: float,
    times=None,
    samples: int = 1001,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
) -> Trajectory:
    """Integrate ``model`` from ``x0`` under ``schedule`` over ``[0, t_final]``.

    Parameters
    ----------
    model : HerdingModel
    x0 : (4 (M + N),) array, initial state
    schedule : Schedule
        Constant, off-bang-off, piecewise-constant or feedback controls.
    t_final : float
    times : array, optional
        Output grid; default ``samples`` equally spaced times.  Every switching
        time of the schedule is added to the grid.
    rtol, atol : float
        CVODES tolerances.

    Returns
    -------
    Trajectory
        Row k of its controls acts on ``[t_k, t_{k+1})``; under feedback it is
        the control at ``t_k``.
    """
    return _simulator(model, float(rtol), float(atol)).run(x0, schedule, float(t_final), times=times, samples=samples)


def simulate_intervals(model: HerdingModel, starts, times, kappa_p, kappa_c, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL) -> np.ndarray:
    """Each interval ``[times[k], times[k+1]]`` integrated on its own from ``starts[k]`` with constant controls.

    Parameters
    ----------
    starts : (K, n_x) states at the start of each interval
    times : (K + 1,) grid
    kappa_p, kappa_c : (K, M) the controls on each interval

    Returns
    -------
    (K, n_x) array: the states at the interval ends.  Used to measure a
    transcription's local error apart from any instability of the trajectory.
    """
    starts = np.atleast_2d(np.asarray(starts, float))
    K = starts.shape[0]
    h = np.diff(np.asarray(times, float))
    if h.shape != (K,) or np.any(h <= 0):
        raise ValueError(f"times must be {K + 1} increasing values for {K} intervals")
    return advance(model, starts, h, kappa_p, kappa_c, rtol, atol)


def advance(model: HerdingModel, starts, steps, kappa_p, kappa_c, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL) -> np.ndarray:
    """Row by row: the state ``steps[k] >= 0`` after ``starts[k]`` under the constant controls of row k; (K, n_x)."""
    starts = np.atleast_2d(np.asarray(starts, float))
    K = starts.shape[0]
    steps = np.asarray(steps, float).ravel()
    if steps.shape != (K,) or np.any(steps < 0):
        raise ValueError(f"steps must be {K} values >= 0")
    params = np.vstack([steps[None, :], np.asarray(kappa_p, float).reshape(K, -1).T, np.asarray(kappa_c, float).reshape(K, -1).T])
    step = _simulator(model, rtol, atol).constant_step()
    moving = steps > 0
    ends = starts.copy()
    if moving.any():
        try:
            out = np.asarray(step.map(int(moving.sum()))(x0=starts[moving].T, p=params[:, moving])["xf"]).T
        except RuntimeError as exc:
            raise SimulationError(f"integrator failed: {exc}") from None
        ends[moving] = out
    if not np.all(np.isfinite(ends)):
        raise SimulationError("the state became non-finite (agents collided?)")
    return ends

"""Forward simulation of the herding model under a control schedule.

The adaptive integrator is CasADi's CVODES.  It integrates each stretch on which the right-hand side is
smooth -- a segment of the schedule with constant controls, or a feedback law between two of its mode
switches -- in one run, restarted only where the controls switch (or a hysteresis law changes mode),
and reports the output times inside the stretch from that one run: the output grid does not change the
trajectory (a restart at every output row would, on an unstable trajectory: each restart starts CVODES
afresh, and the instability amplifies what that costs).  Herds of :data:`NONSTIFF_FROM_EVADERS` evaders or
more are integrated by Adams' method with functional iteration (CVODES's non-stiff mode): BDF's Newton
iteration factorises the dense Jacobian of a state of 4 (M + N) entries, which dominates a large herd's
run; a stretch on which Adams fails is integrated again by BDF.  With the default tolerances
(``rtol = atol = 1e-10``) final positions are right to about 1e-8 over the paper's horizons (checked in
the tests against a hundred times tighter run).  An optional ``quadrature`` (a function of the state and
the controls, e.g. a problem's cost integrand, :mod:`ocp.costs`) is integrated alongside.
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .herding import HerdingModel
from .schedules import Schedule, Segment
from .trajectory import Trajectory

__all__ = ["simulate", "simulate_intervals", "advance", "Simulator", "SimulationError", "DEFAULT_RTOL", "DEFAULT_ATOL",
           "NONSTIFF_FROM_EVADERS", "integration_method"]

DEFAULT_RTOL = 1e-10
DEFAULT_ATOL = 1e-10
# Switching times of a hysteresis law are located to this many time units.
EVENT_TOL = 1e-10
# Herds of this many evaders or more are integrated by Adams' method (the module docstring), where BDF's dense
# Newton iteration is what the run costs (docs/large-herds.md has the timings); no experiment of the paper's is that large.
NONSTIFF_FROM_EVADERS = 32
# CVODES's options of each method ("bdf": its default, Newton iteration with a dense direct solver).
_METHOD_OPTIONS = {"bdf": {}, "adams": {"linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"}}
# Integrators kept per simulator (each output grid of a stretch, normalised to [0, 1], is one integrator).
_CACHE_SIZE = 128


class SimulationError(RuntimeError):
    """The integrator failed (typically agents collided, where f_e is singular)."""


def integration_method(model: HerdingModel) -> str:
    """CVODES's method for ``model``: "adams" for herds of :data:`NONSTIFF_FROM_EVADERS` evaders or more, else "bdf"."""
    return "adams" if model.n_evaders >= NONSTIFF_FROM_EVADERS else "bdf"


@dataclass
class _Run:
    """One stretch's outputs: the states (n, n_x) and the cumulative quadratures (n, n_q) at its output times."""

    states: np.ndarray
    integrals: np.ndarray


class Simulator:
    """Integrators for one model, built once per output grid and reused.

    Each integrator advances the state over a stretch of length ``h`` given as a parameter (time
    scaled to [0, 1]) and reports it at fixed fractions of the stretch; it carries the running cost
    ``(1/M) sum_j kappa_c_j^2`` as a quadrature, and the ``quadrature`` of a run after it.
    """

    def __init__(self, model: HerdingModel, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, max_steps: int = 200000):
        self._model = weakref.ref(model)
        self.options = {"reltol": float(rtol), "abstol": float(atol), "max_num_steps": int(max_steps)}
        self.method = integration_method(model)
        self._integrators: OrderedDict = OrderedDict()
        self._feedback_fns: dict = {}

    @property
    def model(self) -> HerdingModel:
        # A weak reference, so the per-model cache below does not keep models alive.
        return self._model()

    def _integrator(self, law, mode: int, quadrature, fractions: tuple, method: str | None = None) -> ca.Function:
        """CVODES over one stretch, reporting at ``fractions`` of it; controls as parameters (``law`` None) or a feedback law's;
        by ``method`` (default: :attr:`method`)."""
        method = method or self.method
        key = (law, mode, id(quadrature), fractions, method)
        hit = self._integrators.get(key)
        if hit is not None and hit[0] is quadrature:
            self._integrators.move_to_end(key)
            return hit[1]
        model = self.model
        x, h = ca.SX.sym("x", model.n_states), ca.SX.sym("h")
        if law is None:
            kp, kc = ca.SX.sym("kappa_p", model.n_drivers), ca.SX.sym("kappa_c", model.n_drivers)
            p = ca.vertcat(h, kp, kc)
        else:
            kp, kc = law.controls(model, x, mode)
            p = h
        quad = [ca.sumsqr(kc) / model.n_drivers]
        if quadrature is not None:
            quad.append(ca.vec(quadrature(x, kp, kc)))
        dae = {"x": x, "p": p, "ode": h * model.rhs(x, kp, kc), "quad": h * ca.vertcat(*quad)}
        fun = ca.integrator("simulate", "cvodes", dae, 0.0, list(fractions), self.options | _METHOD_OPTIONS[method])
        self._integrators[key] = (quadrature, fun)
        if len(self._integrators) > _CACHE_SIZE:
            self._integrators.popitem(last=False)
        return fun

    def stretch(self, x, h: float, fractions, kappa_p=None, kappa_c=None, law=None, mode: int = 0, quadrature=None) -> _Run:
        """Integrate from ``x`` over a stretch of length ``h`` in one run: the states and cumulative quadratures at the
        ``fractions`` (increasing, in (0, 1]) of it.  Constant controls, or (``law``) a feedback law in ``mode``."""
        fractions = tuple(round(float(f), 13) for f in fractions)
        p = [h] if law is not None else np.concatenate([[h], np.asarray(kappa_p, float).ravel(), np.asarray(kappa_c, float).ravel()])
        out = self.integrate(lambda method: self._integrator(law, mode, quadrature, fractions, method)(x0=x, p=p))
        states = np.asarray(out["xf"]).reshape(-1, len(fractions), order="F").T
        if not np.all(np.isfinite(states)):
            raise SimulationError("the state became non-finite (agents collided?)")
        return _Run(states, np.asarray(out["qf"]).reshape(-1, len(fractions), order="F").T)

    def integrate(self, run):
        """``run(method)`` by this simulator's method, and again by BDF where Adams' functional iteration fails (a stretch too
        stiff for it); a failure of the last raises :class:`SimulationError`."""
        try:
            return run(self.method)
        except RuntimeError as exc:
            if self.method == "bdf":
                raise SimulationError(f"integrator failed: {exc}") from None
        try:
            return run("bdf")
        except RuntimeError as exc:
            raise SimulationError(f"integrator failed: {exc}") from None

    def constant_step(self, method: str | None = None) -> ca.Function:
        """CVODES over one stretch of constant controls to its end (no extra quadrature): ``p = [h, kappa_p, kappa_c]``."""
        return self._integrator(None, 0, None, (1.0,), method)

    def _law_functions(self, law, mode: int):
        """The law's controls ``x -> (kappa_p, kappa_c)`` and switch function ``x -> g`` (None) in ``mode``."""
        # Keyed on the law itself (laws are frozen and hashable), not its id: an id can be reused by a new law once the old one is collected.
        key = (law, mode)
        if key not in self._feedback_fns:
            x = ca.SX.sym("x", self.model.n_states)
            kp, kc = law.controls(self.model, x, mode)
            g = law.switch_function(self.model, x, mode)
            self._feedback_fns[key] = (ca.Function("controls", [x], [ca.vec(kp), ca.vec(kc)]), None if g is None else ca.Function("switch", [x], [g]))
        return self._feedback_fns[key]

    def run(self, x0, schedule: Schedule, final_time: float, times=None, samples: int = 1001, quadrature=None) -> Trajectory:
        """Simulate from ``x0`` over ``[0, final_time]``; see :func:`simulate`."""
        model = self.model
        x0 = np.asarray(x0, dtype=float).ravel()
        if x0.shape != (model.n_states,):
            raise ValueError(f"initial state must have {model.n_states} entries, got {x0.size}")
        if not np.isfinite(final_time) or final_time <= 0:
            raise ValueError(f"final time must be a finite number > 0 (got {final_time})")
        segments = schedule.segments(model.n_drivers, float(final_time))
        grid = np.linspace(0.0, final_time, int(samples)) if times is None else np.asarray(times, dtype=float)
        if grid.ndim != 1 or np.any(np.diff(grid) < 0) or grid[0] < 0 or grid[-1] > final_time * (1 + 1e-12):
            raise ValueError("sample times must be increasing and lie in [0, final_time]")
        cuts = [s.t_start for s in segments] + [float(final_time)]
        out_times = np.unique(np.concatenate([grid, cuts, [0.0]]))
        out_times = out_times[(out_times >= 0) & (out_times <= final_time)]

        rows = _Rows(model.n_drivers)
        x, q = x0.copy(), np.zeros(1 + (0 if quadrature is None else int(quadrature.size1_out(0))))
        for seg in segments:
            inside = out_times[(out_times >= seg.t_start) & (out_times < seg.t_end)]
            stops = np.append(inside, seg.t_end)
            if seg.law is None:
                x, q = self._run_constant(seg, x, q, stops, rows, quadrature)
            else:
                x, q = self._run_feedback(seg, x, q, stops, rows, quadrature)
        # Last row: the final state, with the last interval's controls repeated.
        rows.add(float(final_time), x, rows.kp[-1], rows.kc[-1], q)

        def resample(new_times):
            return self.run(x0, schedule, final_time, times=new_times, quadrature=quadrature)

        Q = np.vstack(rows.q)
        return Trajectory(times=np.asarray(rows.t), states=np.vstack(rows.x), kappa_p=np.vstack(rows.kp), kappa_c=np.vstack(rows.kc),
                          model=model, resample_fn=resample, events=rows.events, running_integral=Q[:, 0].copy(),
                          integrals=None if quadrature is None else Q[:, 1:].copy())

    def _run_constant(self, seg: Segment, x, q, stops, rows, quadrature):
        """One stretch of constant controls: one CVODES run from its start to its end, reporting every output row inside."""
        a, b = float(stops[0]), float(stops[-1])
        rows.add(a, x, seg.kappa_p, seg.kappa_c, q)
        if b <= a:
            return x, q
        run = self.stretch(x, b - a, (stops[1:] - a) / (b - a), seg.kappa_p, seg.kappa_c, quadrature=quadrature)
        for k, t in enumerate(stops[1:-1]):
            rows.add(float(t), run.states[k], seg.kappa_p, seg.kappa_c, q + run.integrals[k])
        return run.states[-1], q + run.integrals[-1]

    def _run_feedback(self, seg: Segment, x, q, stops, rows, quadrature):
        """A feedback law: one CVODES run per mode, from a switch to the next (located by bisection to EVENT_TOL)."""
        law = seg.law
        mode = law.initial_mode(self.model, x)

        def record(t, x, q):
            kp, kc = self._law_functions(law, mode)[0](x)
            rows.add(float(t), x, np.asarray(kp).ravel(), np.asarray(kc).ravel(), q)

        t, b = float(stops[0]), float(stops[-1])
        record(t, x, q)
        remaining = np.asarray(stops[1:], float)
        while remaining.size and t < b:
            L = b - t
            run = self.stretch(x, L, (remaining - t) / L, law=law, mode=mode, quadrature=quadrature)
            g = self._law_functions(law, mode)[1]
            crossed = np.flatnonzero([float(g(s)) > 0 for s in run.states]) if g is not None else np.zeros(0, int)
            if crossed.size == 0:
                for k, tk in enumerate(remaining[:-1]):
                    record(tk, run.states[k], q + run.integrals[k])
                return run.states[-1], q + run.integrals[-1]
            k = int(crossed[0])
            for j in range(k):
                record(remaining[j], run.states[j], q + run.integrals[j])
            t_prev, x_prev, q_prev = (remaining[k - 1], run.states[k - 1], q + run.integrals[k - 1]) if k > 0 else (t, x, q)
            # The switch function crossed zero inside (t_prev, remaining[k]): bisect for the crossing.
            lo, hi = 0.0, float(remaining[k] - t_prev)
            while hi - lo > EVENT_TOL:
                mid = 0.5 * (lo + hi)
                if float(g(self.stretch(x_prev, mid, (1.0,), law=law, mode=mode).states[0])) > 0:
                    hi = mid
                else:
                    lo = mid
            end = self.stretch(x_prev, hi, (1.0,), law=law, mode=mode, quadrature=quadrature)
            x, q, t = end.states[0], q_prev + end.integrals[0], float(t_prev + hi)
            mode = law.next_mode(mode)
            rows.events.append((t, mode))
            remaining = remaining[remaining > t + 1e-15]
            if t < b and (remaining.size == 0 or remaining[0] - t > 1e-15):
                record(t, x, q)
        return x, q


class _Rows:
    """The output rows of a run as they are recorded: time, state, controls acting from it, cumulative quadratures."""

    def __init__(self, n_drivers: int):
        self.t, self.x, self.kp, self.kc, self.q, self.events = [], [], [], [], [], []

    def add(self, t, x, kp, kc, q):
        self.t.append(float(t)), self.x.append(np.asarray(x, float).copy()), self.q.append(np.asarray(q, float).copy())
        self.kp.append(np.asarray(kp, float).ravel()), self.kc.append(np.asarray(kc, float).ravel())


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
    simulator = per_model[key]
    # The cache is keyed by equality: the simulator may have been built for another, equal model, which can be collected
    # while this one is in use (its weak reference then reads None); point it at the caller's, alive for the call.
    if simulator.model is not model:
        simulator._model = weakref.ref(model)
    return simulator


def simulate(
    model: HerdingModel,
    x0,
    schedule: Schedule,
    final_time: float,
    times=None,
    samples: int = 1001,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    quadrature=None,
) -> Trajectory:
    """Integrate ``model`` from ``x0`` under ``schedule`` over ``[0, final_time]``.

    Parameters
    ----------
    model : HerdingModel
    x0 : (4 (M + N),) array, initial state
    schedule : Schedule
        Constant, off-bang-off, piecewise-constant or feedback controls.
    final_time : float
    times : array, optional
        Output grid; default ``samples`` equally spaced times.  Every switching
        time of the schedule is added to the grid.
        The output grid does not change the trajectory (module docstring).
    rtol, atol : float
        CVODES tolerances.
    quadrature : casadi.Function ``(x, kappa_p, kappa_c) -> (q,)``, optional
        Integrated alongside the state (a problem's cost integrand, :attr:`ocp.costs.Pricing.integrand`);
        the trajectory's ``integrals`` (n, q) hold its cumulative integral at each row.

    Returns
    -------
    Trajectory
        Row k of its controls acts on ``[t_k, t_{k+1})``; under feedback it is
        the control at ``t_k``.
    """
    return _simulator(model, float(rtol), float(atol)).run(x0, schedule, float(final_time), times=times, samples=samples, quadrature=quadrature)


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
    simulator = _simulator(model, rtol, atol)
    moving = steps > 0
    ends = starts.copy()
    if moving.any():
        ends[moving] = simulator.integrate(
            lambda method: np.asarray(simulator.constant_step(method).map(int(moving.sum()))(x0=starts[moving].T, p=params[:, moving])["xf"]).T)
    if not np.all(np.isfinite(ends)):
        raise SimulationError("the state became non-finite (agents collided?)")
    return ends

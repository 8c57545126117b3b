"""Guiding the herd through waypoints in order (the paper's Figure 4, ``multi_target``).

Two ways to pass the evaders' barycenter through ``w_1, ..., w_P``:

* :func:`concatenated_off_bang_off` -- the paper's construction, waypoint by
  waypoint: from the state at the previous arrival, kappa_c is off for
  ``t_on``, on (``+-kappa_c``) for ``d_on`` and off again until the barycenter
  passes through the waypoint.  ``t_on`` and the sign come from a scan, and
  ``(d_on, d_off)`` from a small least-squares fit on an RK4 rollout; the next
  segment starts from the adaptive integrator's state at the arrival, so
  fitting errors do not accumulate.
* the multi-phase optimal control problem :class:`ocp.problem.WaypointsProblem`
  (P phases, each of free duration ``T_p`` and K control intervals)::

      J = weight sum_p (1/N) sum_i |u_ei(T_1 + ... + T_p) - w_p|^2
          + (delta_running / M) sum_j int kappa_c_j^2 dt + delta_time (T_1 + ... + T_P)

  transcribed by either method of :mod:`ocp.methods` and solved by
  :func:`ocp.engine.solve_problem` like every other problem (gbr's IPOPT
  options, structured derivatives, CVODES verification), warm-started from the
  concatenated off-bang-off control (:class:`WaypointWarmStart`).

:func:`solve_waypoints` runs both on a problem (its result, a :class:`ocp.Solution` like every solve's, carries the
chain beside the optimum); :func:`compare_waypoints` is the same from ``(model, x0, waypoints)`` and keyword options.
Figure 4's data are in the catalogue (``problems.catalog.get("fig4")``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from models import PiecewiseSchedule, SimulationError, simulate

from .engine import solve_problem
from .methods import WAYPOINTS_METHOD, MultipleShooting
from .options import SolverOptions
from .problem import ControlBounds, WaypointsProblem
from .solution import Solution
from .tuning import problem_defaults
from .warmstart import WarmStart, WarmStartError, _barycenter, _rollout

__all__ = [
    "WaypointSegment",
    "WaypointTrajectory",
    "WaypointWarmStart",
    "RouteWarmStart",
    "DEFAULT_METHOD",
    "concatenated_off_bang_off",
    "solve_waypoints",
    "waypoint_comparison",
    "compare_waypoint_methods",
    "compare_waypoints",
]

# The transcription of a waypoints problem when none is given (ocp.methods.WAYPOINTS_METHOD, which the file format reads).
DEFAULT_METHOD = WAYPOINTS_METHOD

@dataclass(frozen=True)
class WaypointSegment:
    """One off-bang-off segment: kappa_c on over ``[t_on, t_off)``, the arrival at ``t_arrive`` (absolute times)."""

    t_start: float
    t_on: float
    t_off: float
    t_arrive: float
    kappa_c: float
    fit_miss: float


@dataclass
class WaypointTrajectory:
    """A control that visits waypoints in order, with its re-simulation.

    Attributes
    ----------
    method : "off-bang-off" or "multiphase"
    waypoints : (P, 2) array
    schedule : PiecewiseSchedule over ``[0, final_time]``
    arrival_times : (P,) array, absolute times of the passes
    misses : (P,) array, barycenter distance to each waypoint at its arrival time, from
        :func:`models.simulate` of ``schedule`` (CVODES)
    running : float, (1/M) sum_j int kappa_c_j^2 dt (unweighted)
    final_time : float, the last arrival time
    trajectory : Trajectory, the re-simulation (rows at every switching and arrival time)
    seconds : dict
    success, status, iterations : the solver's outcome (multiphase; True/"fitted" for off-bang-off)
    segments : list of WaypointSegment (off-bang-off)
    cost : dict of cost terms as they enter J (multiphase)
    verification : dict, :func:`ocp.engine.verify` of the solution (multiphase)
    own_misses : (P,) array, misses in the NLP's own states (multiphase)
    settings : dict, the transcription and the solver settings (multiphase)
    """

    method: str
    waypoints: np.ndarray
    schedule: PiecewiseSchedule
    arrival_times: np.ndarray
    misses: np.ndarray
    running: float
    final_time: float
    trajectory: object
    seconds: dict
    success: bool = True
    status: str = "fitted"
    iterations: int = 0
    segments: list = field(default_factory=list)
    cost: dict = field(default_factory=dict)
    verification: dict = field(default_factory=dict)
    own_misses: np.ndarray | None = None
    settings: dict = field(default_factory=dict)

    def summary(self) -> dict:
        out = {
            "method": self.method,
            "success": bool(self.success),
            "status": self.status,
            "final_time": float(self.final_time),
            "arrival_times": [float(t) for t in self.arrival_times],
            "misses": [float(m) for m in self.misses],
            "max_miss": float(np.max(self.misses)),
            "running_unweighted": float(self.running),
            "max_abs_kappa_c": float(np.max(np.abs(self.trajectory.kappa_c))),
            "seconds": dict(self.seconds),
        }
        if self.cost:
            out["cost"] = dict(self.cost)
        if self.verification:
            out["verification"] = dict(self.verification)
        if self.method == "multiphase":
            out["iterations"] = int(self.iterations)
        out.update(self.settings)
        if self.segments:
            out["segments"] = [
                {"t_on": s.t_on, "t_off": s.t_off, "t_arrive": s.t_arrive, "kappa_c": s.kappa_c} for s in self.segments
            ]
        return out


# ---------------------------------------------------------------------------
# The paper's construction: off-bang-off segments, waypoint by waypoint


class _Rollouts:
    """Fixed-step RK4 rollouts (:func:`ocp.warmstart._rollout`) of many candidate states at once (constant controls per candidate)."""

    def __init__(self, model, h: float):
        self.model = model
        self.h = float(h)
        self._funs: dict[tuple[int, int, bool], ca.Function] = {}

    def _fun(self, n: int, C: int, barycenter: bool) -> ca.Function:
        key = (n, C, barycenter)
        if key not in self._funs:
            M = self.model.n_drivers
            x, kp, kc = ca.MX.sym("x", self.model.n_states), ca.MX.sym("kp", M), ca.MX.sym("kc", M)
            out = _rollout(self.model, n)(x, kp, kc, n * self.h)
            if barycenter:
                out = _barycenter(self.model, out)
            self._funs[key] = ca.Function("roll", [x, kp, kc], [out]).map(C)
        return self._funs[key]

    def trajectory(self, X, kp, kc, n_steps: int, barycenter: bool = False) -> np.ndarray:
        """States (or with ``barycenter`` only the evaders' barycenter) of every column of X (nx, C)
        after 0..n_steps steps: array (nx or 2, n_steps + 1, C)."""
        X = np.asarray(X, float)
        C = X.shape[1]
        if n_steps == 0:
            first = np.asarray(_barycenter(self.model, X)) if barycenter else X
            return first[:, None, :]
        out = np.asarray(self._fun(int(n_steps), C, barycenter)(X, np.asarray(kp, float), np.asarray(kc, float)))
        return out.reshape(out.shape[0], C, n_steps + 1).transpose(0, 2, 1)  # columns come candidate by candidate


def _first_pass(dist, close):
    """Per column of dist (n, C): index of the first local minimum below ``close`` (or -1), and of the global minimum."""
    n, C = dist.shape
    first = np.full(C, -1)
    below = dist < close
    local = np.zeros_like(below)
    local[1:-1] = (dist[1:-1] <= dist[:-2]) & (dist[1:-1] <= dist[2:])
    local[-1] = dist[-1] <= dist[-2]
    local[0] = dist[0] <= dist[1]
    cand = below & local
    has = cand.any(axis=0)
    first[has] = np.argmax(cand[:, has], axis=0)
    return first, np.argmin(dist, axis=0)


def _fit_segment(model, xs, w, kappa_p, kappa_c, t_on, d_on0, d_off0, h_fit, max_iter: int = 60):
    """Refine (d_on, d_off) so that the barycenter is at ``w`` at the end of the segment.

    Two equations in two unknowns: Levenberg--Marquardt on an RK4 rollout
    (step about ``h_fit``) with its exact Jacobian; where the waypoint cannot
    be reached it ends at the least-squares point.
    """
    M, nx = model.n_drivers, model.n_states
    n0 = int(np.ceil(t_on / h_fit)) if t_on > 0 else 0
    n1 = max(10, int(np.ceil(d_on0 / h_fit)))
    n2 = max(10, int(np.ceil(d_off0 / h_fit)))
    kp = ca.DM(np.full(M, kappa_p))
    on, off = ca.DM(np.full(M, kappa_c)), ca.DM.zeros(M)
    x = ca.MX.sym("x", nx)
    p = ca.MX.sym("p", 2)

    def roll(x_start, kc, duration, n):
        return _rollout(model, n)(x_start, kp, kc, duration)[:, -1]

    x_on = roll(x, off, t_on, n0) if n0 else x
    x_end = roll(roll(x_on, on, p[0], n1), off, p[1], n2)
    r = _barycenter(model, x_end) - ca.DM(w)
    fun = ca.Function("segment", [x, p], [r, ca.jacobian(r, p)])

    q = np.array([d_on0, d_off0], float)
    res, jac = (np.asarray(v) for v in fun(xs, q))
    res = res.ravel()
    lam = 1e-3
    for _ in range(max_iter):
        if np.linalg.norm(res) < 1e-13:
            break
        A = jac.T @ jac
        g = jac.T @ res
        q_new = np.maximum(q - np.linalg.solve(A + lam * (np.diag(np.diag(A)) + 1e-12 * np.eye(2)), g), 0.0)
        res_new, jac_new = (np.asarray(v) for v in fun(xs, q_new))
        res_new = res_new.ravel()
        if np.all(np.isfinite(res_new)) and np.linalg.norm(res_new) < np.linalg.norm(res):
            q, res, jac, lam = q_new, res_new, jac_new, max(lam / 5, 1e-12)
        else:
            lam *= 10
            if lam > 1e8:
                break
    return float(q[0]), float(q[1])


def _segment_pieces(t0, t_on, d_on, d_off, kappa_c, tiny=1e-9):
    """(start, end, kappa_c) pieces of one segment, without empty ones."""
    pieces = []
    a = t0
    for length, value in ((t_on, 0.0), (d_on, kappa_c), (d_off, 0.0)):
        if length > tiny:
            pieces.append((a, a + length, value))
            a += length
    return pieces


def _pieces_schedule(pieces, n_drivers, kappa_p):
    """PiecewiseSchedule from (start, end, kappa_c) pieces covering [0, T] (adjacent equal values merged)."""
    merged = []
    for a, b, v in pieces:
        if merged and merged[-1][2] == v:
            merged[-1] = (merged[-1][0], b, v)
        else:
            merged.append((a, b, v))
    times = [merged[0][0]] + [b for _, b, _ in merged]
    kc = np.array([[v for _, _, v in merged]] * n_drivers)
    kp = np.full_like(kc, kappa_p)
    return PiecewiseSchedule(times, kp, kc)


def _resimulate(model, x0, schedule, arrival_times, waypoints, extra_times=()):
    tf = float(arrival_times[-1])
    grid = np.unique(np.concatenate([np.linspace(0.0, tf, int(20 * tf) + 1), arrival_times, np.asarray(extra_times, float)]))
    grid = grid[grid <= tf]
    traj = simulate(model, x0, schedule, tf, times=grid)
    idx = [int(np.argmin(np.abs(traj.times - t))) for t in arrival_times]
    c = traj.barycenter()
    misses = np.linalg.norm(c[idx] - waypoints, axis=1)
    return traj, misses


def concatenated_off_bang_off(
    model,
    x0,
    waypoints,
    kappa_c: float = 1.0,
    kappa_p: float = 1.0,
    t_on_grid=(0.0, 0.5, 1.0, 2.0),
    max_segment_time: float = 15.0,
    scan_step: float = 0.05,
    fit_step: float = 0.02,
    reach_tolerance: float = 0.05,
) -> WaypointTrajectory:
    """Off-bang-off segments, waypoint by waypoint, through ``waypoints`` in order.

    For each waypoint, from the state at the previous arrival: kappa_c = 0 for
    ``t_on`` (from ``t_on_grid``), ``s kappa_c`` (s = +1 or -1) for ``d_on``,
    0 until the barycenter passes through the waypoint.  A scan by RK4 (step
    ``scan_step``) over ``t_on``, ``s`` and ``d_on`` finds, for each sign, the
    earliest first pass within ``reach_tolerance``; IPOPT then refines
    ``(d_on, d_off)`` for each sign and the sign with the smaller miss (then
    the earlier arrival) is kept.  The next segment starts from CVODES's state
    at the arrival.

    Parameters
    ----------
    model : HerdingModel
    x0 : (4 (M + N),) array
    waypoints : (P, 2) array
    kappa_c : float, magnitude of the circumvention control while on
    kappa_p : float, constant pursuit control
    t_on_grid : delays before switching on to try (multiples of ``scan_step``)
    max_segment_time : longest segment considered

    Returns
    -------
    WaypointTrajectory
    """
    t_start = time.perf_counter()
    x0 = np.asarray(x0, float).ravel()
    waypoints = np.asarray(waypoints, float).reshape(-1, 2)
    if not np.all(np.isfinite(waypoints)):
        raise ValueError("waypoints must be finite numbers")
    if not (np.isfinite(kappa_c) and kappa_c > 0):
        raise ValueError(f"kappa_c = {kappa_c} must be > 0 (both signs are tried)")
    M = model.n_drivers
    ro = _Rollouts(model, scan_step)
    kp_col = np.full((M, 1), kappa_p)
    period = 2 * np.pi * min(model.driver_friction + model.evader_friction) / kappa_c  # one turn at the rotation speed kappa_c / nu
    t_on_grid = sorted({float(t) for t in t_on_grid})
    n_delay = [int(round(t / scan_step)) for t in t_on_grid]

    x_seg, t0 = x0.copy(), 0.0
    segments, pieces = [], []
    for w in waypoints:
        close = reach_tolerance
        # States after each delay (kappa_c off), then along each rotation (kappa_c on): the candidate switch-off states.
        delays = ro.trajectory(x_seg[:, None], kp_col, np.zeros((M, 1)), max(n_delay))[:, :, 0]
        best = {}
        for s in (1.0, -1.0):
            starts, labels = [], []
            for t_on, nd in zip(t_on_grid, n_delay):
                n_on = int(min(period, max_segment_time - t_on) / scan_step)
                Xon = ro.trajectory(delays[:, nd : nd + 1], kp_col, np.full((M, 1), s * kappa_c), n_on)[:, :, 0]
                for k in range(0, n_on + 1, 2):
                    starts.append(Xon[:, k])
                    labels.append((t_on, k * scan_step))
            S = np.column_stack(starts)
            C = S.shape[1]
            n_off = int(max_segment_time / scan_step)
            hist = np.moveaxis(ro.trajectory(S, kp_col, np.zeros((M, 1)), n_off, barycenter=True), 0, -1)  # (n_off + 1, C, 2)
            dist = np.linalg.norm(hist - w, axis=-1)  # (n_off + 1, C)
            total = np.array([a + b for a, b in labels])[None, :] + scan_step * np.arange(n_off + 1)[:, None]
            dist[total > max_segment_time] = np.inf
            first, nearest = _first_pass(dist, close)
            if np.any(first >= 0):
                cols = np.flatnonzero(first >= 0)
                arrive = total[first[cols], cols]
                c = cols[int(np.argmin(arrive))]
                k_off = first[c]
            else:
                c = int(np.argmin(dist[nearest, np.arange(C)]))
                k_off = nearest[c]
            t_on, d_on0 = labels[c]
            d_off0 = k_off * scan_step
            d_on, d_off = _fit_segment(model, x_seg, w, kappa_p, s * kappa_c, t_on, max(d_on0, scan_step), max(d_off0, scan_step), fit_step)
            seg_pieces = _segment_pieces(t0, t_on, d_on, d_off, s * kappa_c) or [(t0, t0 + 1e-6, 0.0)]  # already there
            rel = [(a - t0, b - t0, v) for a, b, v in seg_pieces]
            sched = _pieces_schedule(rel, M, kappa_p)
            dur = rel[-1][1]
            traj = simulate(model, x_seg, sched, dur, times=np.array([0.0, dur]))
            miss = float(np.linalg.norm(np.asarray(_barycenter(model, traj.final_state[:, None])).ravel() - w))
            best[s] = (miss, t0 + dur, seg_pieces, traj.final_state, t_on, d_on, d_off)
        # Keep the sign that reaches (the earlier arrival among those within tolerance), else the smaller miss.
        ok = [s for s in best if best[s][0] <= close]
        s = min(ok, key=lambda s: best[s][1]) if ok else min(best, key=lambda s: best[s][0])
        miss, t_arr, seg_pieces, x_arr, t_on, d_on, d_off = best[s]
        segments.append(WaypointSegment(t0, t0 + t_on, t0 + t_on + d_on, t_arr, s * kappa_c, miss))
        pieces += seg_pieces
        x_seg, t0 = x_arr, t_arr

    schedule = _pieces_schedule(pieces, M, kappa_p)
    arrival = np.array([s.t_arrive for s in segments])
    t_fit = time.perf_counter() - t_start
    traj, misses = _resimulate(model, x0, schedule, arrival, waypoints)
    seconds = {"fit": t_fit, "verify": time.perf_counter() - t_start - t_fit}
    return WaypointTrajectory(
        method="off-bang-off",
        waypoints=waypoints,
        schedule=schedule,
        arrival_times=arrival,
        misses=misses,
        running=float(traj.running_cost()),
        final_time=float(arrival[-1]),
        trajectory=traj,
        seconds=seconds,
        success=bool(np.all(misses <= reach_tolerance)),
        status="fitted" if np.all(misses <= reach_tolerance) else "missed",
        segments=segments,
    )


# ---------------------------------------------------------------------------
# The multi-phase OCP on the shared machinery


@dataclass(frozen=True, eq=False)
class WaypointWarmStart(WarmStart):
    """The concatenated off-bang-off control as the warm start of a :class:`WaypointsProblem`.

    ``initial(problem)`` returns the phase durations (the chain's arrival intervals, within the
    problem's duration bounds) and the chain's schedule.  ``chain``: a
    :func:`concatenated_off_bang_off` result for the same model, x0 and waypoints (computed when
    not given, with ``kappa_c``, kappa_p the pursuit upper bound and the problem's reach tolerance).
    """

    kappa_c: float = 1.0
    chain: WaypointTrajectory | None = None
    kind = "off-bang-off-chain"

    def describe(self) -> dict:
        out = {"kind": self.kind, "kappa_c": float(self.kappa_c)}
        if self.chain is not None:
            out["arrival_times"] = [float(t) for t in self.chain.arrival_times]
        return out

    def construction(self, problem) -> WaypointTrajectory:
        if self.chain is not None:
            return self.chain
        return concatenated_off_bang_off(problem.model, problem.x0, problem.waypoints, kappa_c=self.kappa_c,
                                         kappa_p=problem.controls.pursuit[1], reach_tolerance=problem.reach_tolerance)

    def initial(self, problem):
        if not isinstance(problem, WaypointsProblem):
            raise TypeError("WaypointWarmStart is the warm start of a WaypointsProblem")
        chain = self.construction(problem)
        if len(chain.arrival_times) != problem.phases:
            raise ValueError(f"waypoint warm start: the chain has {len(chain.arrival_times)} arrivals for {problem.phases} waypoints")
        durations = np.clip(np.diff(np.concatenate([[0.0], chain.arrival_times])), *problem.duration_bounds)
        return durations, chain.schedule


@dataclass(frozen=True, eq=False)
class RouteWarmStart(WarmStart):
    """A guidance problem's warm start along a ``route``: the off-bang-off chain (:func:`concatenated_off_bang_off`) through
    the route's points and then the target, its control and its last arrival as the final time.

    For a world whose straight way is blocked (a corridor's bend, a wall to go round): the default starts ignore the world,
    and a chain that already follows the way leaves IPOPT a nearby optimum to find (``route`` e.g. ``((2, 0),)``, the bend).
    """

    route: tuple = ()
    kappa_c: float = 1.0
    kind = "route"

    def __post_init__(self):
        pts = np.asarray(self.route, float)
        if pts.ndim != 2 or pts.shape[1] != 2 or not len(pts) or not np.all(np.isfinite(pts)):
            raise WarmStartError(f"route warm start: route = {list(self.route)} must be points [[x, y], ...] to pass before the target")
        object.__setattr__(self, "route", tuple((float(x), float(y)) for x, y in pts))

    def describe(self) -> dict:
        return {"kind": self.kind, "route": [list(p) for p in self.route], "kappa_c": float(self.kappa_c)}

    def initial(self, problem):
        from .warmstart import final_time_in_bounds

        points = np.vstack([np.asarray(self.route, float), np.asarray(problem.target, float)[None, :]])
        chain = concatenated_off_bang_off(problem.model, problem.x0, points, kappa_c=self.kappa_c, kappa_p=problem.controls.pursuit[1],
                                          reach_tolerance=problem.reach_tolerance)
        return final_time_in_bounds(problem, float(chain.final_time), "route warm start"), chain.schedule


def _multiphase_trajectory(sol: Solution) -> WaypointTrajectory:
    """A multi-phase solution as a :class:`WaypointTrajectory`: its controls re-simulated by CVODES on a fine grid."""
    problem = sol.problem
    arrival = sol.arrival_times
    t0 = time.perf_counter()
    try:
        traj, misses = _resimulate(problem.model, problem.x0, sol.schedule(), arrival, problem.waypoints, extra_times=sol.times)
        running = float(traj.running_cost())
    except SimulationError:  # an iterate far from any solution (e.g. max_iter reached early)
        traj, misses, running = sol.trajectory(), np.full(problem.phases, np.inf), float(sol.running_unweighted)
    seconds = dict(sol.seconds) | {"resimulate": time.perf_counter() - t0}
    return WaypointTrajectory(
        method="multiphase",
        waypoints=problem.waypoints,
        schedule=sol.schedule(),
        arrival_times=arrival,
        misses=misses,
        running=running,
        final_time=float(sol.final_time),
        trajectory=traj,
        seconds=seconds,
        success=sol.success,
        status=sol.status,
        iterations=sol.iterations,
        cost=dict(sol.cost) | {"running_unweighted": float(sol.running_unweighted)},
        verification=dict(sol.verification),
        own_misses=sol.own_misses,
        settings={"transcription": sol.method.describe(), "solver": dict(sol.raw.get("solver", {}))},
    )


def solve_waypoints(problem: WaypointsProblem, method=None, solver: SolverOptions | None = None, kappa_c: float = 1.0,
                    warm_start=None, kind_defaults: dict | None = None, off_bang_off: WaypointTrajectory | None = None,
                    progress=None) -> Solution:
    """A waypoints problem both ways: the concatenated off-bang-off control, and the multi-phase OCP warm-started from it.

    Parameters
    ----------
    problem : WaypointsProblem
    method : MultipleShooting or DirectCollocation, ``intervals`` per phase (default :data:`DEFAULT_METHOD`)
    solver : SolverOptions (default ``SolverOptions()``)
    kappa_c : float, the magnitude of kappa_c while on in the off-bang-off construction
    warm_start : the multi-phase OCP's warm start (default :class:`WaypointWarmStart` of the construction)
    kind_defaults : IPOPT options of the kind (default :func:`ocp.tuning.problem_defaults`); ``solver.options`` override them
    off_bang_off : a :func:`concatenated_off_bang_off` of this problem computed before (default: computed here, with
        ``kappa_c``, kappa_p the pursuit upper bound and the problem's reach tolerance)
    progress : ``progress(event, **info)``, as for :func:`ocp.solve` (the chain is the phase "off-bang-off chain")

    Returns
    -------
    Solution
        The multi-phase solution, judged like any solve (its IPOPT status, ``accepted``, ``verified``), with the two
        trajectories in ``related``: ``"off-bang-off"`` (the paper's chain) and ``"multiphase"`` (this solution's
        controls re-simulated by CVODES on a fine grid), both :class:`WaypointTrajectory`;
        :func:`waypoint_comparison` puts them side by side.
    """
    if not isinstance(problem, WaypointsProblem):
        raise TypeError(f"solve_waypoints solves a WaypointsProblem, not a {type(problem).__name__}")
    method = DEFAULT_METHOD if method is None else method
    solver = SolverOptions() if solver is None else solver
    if progress is not None:
        progress("phase", name="off-bang-off chain")
    chain = off_bang_off if off_bang_off is not None else WaypointWarmStart(kappa_c).construction(problem)
    warm = WaypointWarmStart(kappa_c, chain=chain) if warm_start is None else warm_start
    sol = solve_problem(problem, method, warm, solver, problem_defaults(problem) if kind_defaults is None else kind_defaults,
                        progress=progress)
    sol.related = {"off-bang-off": chain, "multiphase": _multiphase_trajectory(sol)}
    return sol


def waypoint_comparison(sol: Solution) -> dict:
    """A :func:`solve_waypoints` solution's two trajectories side by side (:func:`compare_waypoint_methods`)."""
    return compare_waypoint_methods(sol.related["off-bang-off"], sol.related["multiphase"])


def compare_waypoint_methods(a: WaypointTrajectory, b: WaypointTrajectory) -> dict:
    """Side by side: total time, (1/M) sum int kappa_c^2, arrival times, misses, seconds of two waypoint controls."""
    out = {a.method: a.summary(), b.method: b.summary()}
    out["difference"] = {
        "final_time": float(b.final_time - a.final_time),
        "running_unweighted": float(b.running - a.running),
        "max_miss": float(np.max(b.misses) - np.max(a.misses)),
    }
    return out


def compare_waypoints(
    model,
    x0,
    waypoints,
    intervals_per_phase: int = 30,
    kappa_c: float = 1.0,
    delta_running: float = 1e-3,
    delta_time: float = 1e-2,
    substeps: int = 4,
    pursuit=(1.0, 1.0),
    circumvention=(-5.0, 5.0),
    duration_bounds=(0.05, 30.0),
    waypoint_weight: float = 1.0,
    max_iter: int = 3000,
    tol: float = 1e-8,
    ipopt_options: dict | None = None,
    reach_tolerance: float = 0.05,
) -> Solution:
    """:func:`solve_waypoints` from data and keyword options: multiple shooting with ``intervals_per_phase``
    intervals per phase and ``substeps`` RK4 steps each, IPOPT with ``max_iter``, ``tol`` and ``ipopt_options``."""
    problem = WaypointsProblem(model, x0, waypoints, delta_running, delta_time, tuple(duration_bounds),
                               ControlBounds(tuple(pursuit), tuple(circumvention)), reach_tolerance, waypoint_weight=waypoint_weight)
    method = MultipleShooting(int(intervals_per_phase), int(substeps))
    solver = SolverOptions(int(max_iter), float(tol), dict(ipopt_options or {}))
    return solve_waypoints(problem, method, solver, kappa_c=kappa_c)

"""Guiding the herd through waypoints in order (the paper's Figure 4, ``multi_target``).

Two ways to pass the evaders' barycenter through ``w_1, ..., w_P``:

* :func:`concatenated_off_bang_off` -- the paper's construction, waypoint by
  waypoint: from the state at the previous arrival, kappa_c is off for
  ``t_on``, on (``+-kappa_c``) for ``d_on`` and off again until the barycenter
  passes through the waypoint.  ``t_on`` and the sign come from a scan, and
  ``(d_on, d_off)`` from a small IPOPT fit on an RK4 rollout; the next segment
  starts from the adaptive integrator's state at the arrival, so fitting errors
  do not accumulate.
* :func:`multiphase_waypoints` -- one optimal control problem with P phases,
  each with its own free duration ``T_p`` (time scaling per phase) and K
  piecewise-constant control intervals, transcribed by multiple shooting (RK4
  substeps)::

      J = weight sum_p (1/N) sum_i |u_ei(T_1 + ... + T_p) - w_p|^2
          + (delta_running / M) sum_j int kappa_c_j^2 dt + delta_time (T_1 + ... + T_P)

  warm-started from the concatenated off-bang-off control and verified by
  re-simulating its controls with :func:`models.simulate`.

:func:`compare_waypoint_methods` puts the two side by side and
:func:`compare_waypoints` runs both on the same data;
:func:`figure4_scenario` is the paper's setting (its initial data are not
given; Figure 3's are assumed: driver (-3, 0), evader (0, 0), at rest).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from models import HerdingModel, PiecewiseSchedule, simulate
from models.rk4 import rk4_function

from .variables import VariableBlocks

__all__ = [
    "FIGURE4_WAYPOINTS",
    "figure4_scenario",
    "WaypointSegment",
    "WaypointTrajectory",
    "concatenated_off_bang_off",
    "multiphase_waypoints",
    "compare_waypoint_methods",
    "compare_waypoints",
    "figure4",
]

FIGURE4_WAYPOINTS = ((3.0, 3.0), (4.5, 5.0), (6.0, 1.0), (9.0, 3.0), (7.5, 5.0), (6.0, 7.0))


def figure4_scenario():
    """``(model, x0, waypoints)`` of Figure 4: 1 driver (-3, 0), 1 evader (0, 0) (Figure 3's data, assumed), six waypoints."""
    model = HerdingModel(1, 1)
    x0 = model.initial_state([[-3.0, 0.0]], [[0.0, 0.0]])
    return model, x0, np.asarray(FIGURE4_WAYPOINTS, float)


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
        :func:`models.simulate` of ``schedule``
    running : float, (1/M) sum_j int kappa_c_j^2 dt (unweighted)
    final_time : float, the last arrival time
    trajectory : Trajectory, the re-simulation (rows at every switching and arrival time)
    seconds : dict
    success, status, iterations : the solver's outcome (multiphase; True/"fitted" for off-bang-off)
    segments : list of WaypointSegment (off-bang-off)
    cost : dict of cost terms as they enter J (multiphase)
    verification : dict, ``max_position_error`` between the NLP's states and the re-simulation (multiphase)
    own_misses : (P,) array, misses in the NLP's own states (multiphase)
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
        if self.iterations:
            out["iterations"] = int(self.iterations)
        if self.segments:
            out["segments"] = [
                {"t_on": s.t_on, "t_off": s.t_off, "t_arrive": s.t_arrive, "kappa_c": s.kappa_c} for s in self.segments
            ]
        return out


# ---------------------------------------------------------------------------
# RK4 helpers


def _barycenter(model, X):
    """Barycenter of the evaders for states as columns of X (numpy (nx, n) or CasADi)."""
    L = model.layout
    return sum(X[L.evader_position(i), :] for i in range(model.n_evaders)) / model.n_evaders


def _evader_mean_sq(model, x, w):
    """(1/N) sum_i |u_ei - w|^2 (CasADi)."""
    L = model.layout
    return sum(ca.sumsqr(x[L.evader_position(i)] - w) for i in range(model.n_evaders)) / model.n_evaders


class _Rollouts:
    """Fixed-step RK4 rollouts of many candidate states at once (constant controls per candidate)."""

    def __init__(self, model, h: float):
        self.model = model
        self.h = float(h)
        self.step = rk4_function(model)
        self._funs: dict[tuple[int, int], ca.Function] = {}

    def _fun(self, n: int, C: int, barycenter: bool) -> ca.Function:
        key = (n, C, barycenter)
        if key not in self._funs:
            M = self.model.n_drivers
            x, kp, kc = ca.MX.sym("x", self.model.n_states), ca.MX.sym("kp", M), ca.MX.sym("kc", M)
            acc = self.step.mapaccum("roll", n)
            out = acc(x, ca.repmat(kp, 1, n), ca.repmat(kc, 1, n), self.h)
            if barycenter:
                out = _barycenter(self.model, out)
            self._funs[key] = ca.Function("roll", [x, kp, kc], [out]).map(C)
        return self._funs[key]

    def trajectory(self, X, kp, kc, n_steps: int, barycenter: bool = False) -> np.ndarray:
        """States (or with ``barycenter`` only the evaders' barycenter) of every column of X (nx, C)
        after 0..n_steps steps: array (nx or 2, n_steps + 1, C)."""
        X = np.asarray(X, float)
        C = X.shape[1]
        first = np.asarray(_barycenter(self.model, X)) if barycenter else X
        if n_steps == 0:
            return first[:, None, :]
        out = np.asarray(self._fun(int(n_steps), C, barycenter)(X, np.asarray(kp, float), np.asarray(kc, float)))
        out = out.reshape(first.shape[0], C, n_steps).transpose(0, 2, 1)  # columns come candidate by candidate
        return np.concatenate([first[:, None, :], out], axis=1)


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
    step = rk4_function(model)
    n0 = int(np.ceil(t_on / h_fit)) if t_on > 0 else 0
    n1 = max(10, int(np.ceil(d_on0 / h_fit)))
    n2 = max(10, int(np.ceil(d_off0 / h_fit)))
    kp = ca.DM(np.full(M, kappa_p))
    on, off = ca.DM(np.full(M, kappa_c)), ca.DM.zeros(M)
    x = ca.MX.sym("x", nx)
    p = ca.MX.sym("p", 2)

    def roll(x_start, kc, duration, n):
        return step.mapaccum("roll", n)(x_start, ca.repmat(kp, 1, n), ca.repmat(kc, 1, n), duration / n)[:, -1]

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
# One multi-phase optimal control problem


def _phase_averages(schedule, model, phase_times, K):
    """Average controls (M, P K) over K equal intervals per phase, from a piecewise schedule."""
    M = model.n_drivers
    segs = schedule.segments(M, float(phase_times[-1]))
    grid = np.concatenate([np.linspace(phase_times[p], phase_times[p + 1], K + 1)[:-1] for p in range(len(phase_times) - 1)] + [[phase_times[-1]]])
    kp = np.zeros((M, grid.size - 1))
    kc = np.zeros((M, grid.size - 1))
    for s in segs:
        for k in range(grid.size - 1):
            overlap = min(s.t_end, grid[k + 1]) - max(s.t_start, grid[k])
            if overlap > 0:
                kp[:, k] += overlap * s.kappa_p
                kc[:, k] += overlap * s.kappa_c
    h = np.diff(grid)
    return grid, kp / h, kc / h


def multiphase_waypoints(
    model,
    x0,
    waypoints,
    intervals_per_phase: int = 30,
    delta_running: float = 1e-3,
    delta_time: float = 1e-2,
    warm_start: WaypointTrajectory | None = None,
    substeps: int = 4,
    pursuit=(1.0, 1.0),
    circumvention=(-5.0, 5.0),
    duration_bounds=(0.05, 30.0),
    waypoint_weight: float = 1.0,
    max_iter: int = 3000,
    tol: float = 1e-8,
    ipopt_options: dict | None = None,
    reach_tolerance: float = 0.05,
) -> WaypointTrajectory:
    """One OCP through all waypoints: P phases with free durations, multiple shooting, IPOPT.

    Parameters
    ----------
    model, x0, waypoints : as :func:`concatenated_off_bang_off`
    intervals_per_phase : int, K control intervals per phase (each of length ``T_p / K``)
    delta_running, delta_time : float, weights of (1/M) sum_j int kappa_c_j^2 and of the total time
    warm_start : WaypointTrajectory, default :func:`concatenated_off_bang_off` of the same data
    substeps : int, RK4 steps per interval
    pursuit, circumvention : (lower, upper) bounds of kappa_p and kappa_c (default kappa_p = 1)
    duration_bounds : (lower, upper) bounds of each phase's duration
    waypoint_weight : float, weight of the waypoint term

    Returns
    -------
    WaypointTrajectory
        ``success`` is IPOPT's, ``verification["max_position_error"]`` the gap
        to the CVODES re-simulation of its controls at the nodes, ``misses``
        from that re-simulation.
    """
    x0 = np.asarray(x0, float).ravel()
    waypoints = np.asarray(waypoints, float).reshape(-1, 2)
    P, K, M, nx = waypoints.shape[0], int(intervals_per_phase), model.n_drivers, model.n_states
    if K < 1 or int(substeps) < 1:
        raise ValueError("intervals_per_phase and substeps must be >= 1")
    seconds = {}
    if warm_start is None:
        warm_start = concatenated_off_bang_off(model, x0, waypoints)
        seconds["warm_start_fit"] = warm_start.seconds.get("fit", 0.0)

    t0 = time.perf_counter()
    v = VariableBlocks()
    X = v.add("X", (nx, P * K + 1))
    v.blocks["X"].lower[:, 0] = x0
    v.blocks["X"].upper[:, 0] = x0
    kp = v.add("kappa_p", (M, P * K), *pursuit)
    kc = v.add("kappa_c", (M, P * K), *circumvention)
    T = v.add("T", (1, P), *duration_bounds)

    step = rk4_function(model)
    x, kps, kcs = model.symbols()
    h = ca.SX.sym("h")
    xk = x
    for _ in range(int(substeps)):
        xk = step(xk, kps, kcs, h / substeps)
    interval = ca.Function("interval", [x, kps, kcs, h], [xk])
    hs = ca.kron(T, ca.DM.ones(1, K)) / K  # (1, P K): phase p's intervals have length T_p / K
    x_next = interval.map(P * K)(X[:, :-1], kp, kc, hs)
    g = ca.vec(x_next - X[:, 1:])
    waypoint_terms = [_evader_mean_sq(model, X[:, (p + 1) * K], ca.DM(waypoints[p])) for p in range(P)]
    running = ca.sum2(hs * ca.sum1(kc**2)) / M
    total_time = ca.sum2(T)
    terms = {"waypoints": waypoint_weight * sum(waypoint_terms), "running": delta_running * running, "time": delta_time * total_time}
    J = sum(terms.values())
    opts = {"ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol), "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False}
    for key, value in (ipopt_options or {}).items():
        opts[key if "." in key else f"ipopt.{key}"] = value
    solver = ca.nlpsol("waypoints", "ipopt", {"x": v.vector, "f": J, "g": g}, opts)
    cost_fun = ca.Function("terms", [v.vector], [*terms.values(), running], ["w"], [*terms.keys(), "running_unweighted"])
    seconds["build"] = time.perf_counter() - t0

    # Warm start: the off-bang-off durations; its controls averaged over each phase's intervals; states by simulation.
    t0 = time.perf_counter()
    phase_times = np.concatenate([[0.0], warm_start.arrival_times])
    lo, hi = duration_bounds
    durations = np.clip(np.diff(phase_times), lo, hi)
    phase_times = np.concatenate([[0.0], np.cumsum(durations)])
    grid, kp0, kc0 = _phase_averages(warm_start.schedule, model, phase_times, K)
    kp0 = np.clip(kp0, *pursuit)
    kc0 = np.clip(kc0, *circumvention)
    traj0 = simulate(model, x0, PiecewiseSchedule(grid, kp0, kc0), float(grid[-1]), times=grid)
    w0 = v.pack({"X": traj0.states.T, "kappa_p": kp0, "kappa_c": kc0, "T": durations[None, :]})
    seconds["warm_start"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    res = solver(x0=w0, lbx=v.lower, ubx=v.upper, lbg=0.0, ubg=0.0)
    seconds["solve"] = time.perf_counter() - t0
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    w = np.asarray(res["x"]).ravel()
    blocks = v.unpack(w)
    cost = {k: float(val) for k, val in cost_fun(w=w).items()}
    running_unweighted = cost.pop("running_unweighted")
    cost["total"] = float(res["f"])

    durations = blocks["T"].ravel()
    phase_times = np.concatenate([[0.0], np.cumsum(durations)])
    node_times = np.concatenate([np.linspace(phase_times[p], phase_times[p + 1], K + 1)[:-1] for p in range(P)] + [[phase_times[-1]]])
    schedule = PiecewiseSchedule(node_times, blocks["kappa_p"], blocks["kappa_c"])
    own_states = blocks["X"].T
    own_c = np.asarray(_barycenter(model, blocks["X"][:, K::K])).T
    own_misses = np.linalg.norm(own_c - waypoints, axis=1)

    t0 = time.perf_counter()
    arrival = phase_times[1:]
    tf = float(phase_times[-1])
    traj = simulate(model, x0, schedule, tf, times=np.unique(np.concatenate([node_times, np.linspace(0.0, tf, int(20 * tf) + 1)])))
    nodes = np.searchsorted(traj.times, node_times)
    L = model.layout
    gap = L.position_gap(own_states, traj.states[nodes])
    idx = [int(np.argmin(np.abs(traj.times - t))) for t in arrival]
    misses = np.linalg.norm(traj.barycenter()[idx] - waypoints, axis=1)
    seconds["verify"] = time.perf_counter() - t0
    success = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    return WaypointTrajectory(
        method="multiphase",
        waypoints=waypoints,
        schedule=schedule,
        arrival_times=arrival,
        misses=misses,
        running=float(traj.running_cost()),
        final_time=float(phase_times[-1]),
        trajectory=traj,
        seconds=seconds,
        success=success,
        status=status,
        iterations=int(stats.get("iter_count", -1)),
        cost=cost | {"running_unweighted": running_unweighted},
        verification={"max_position_error": gap, "integrator": "cvodes"},
        own_misses=own_misses,
    )


def compare_waypoint_methods(a: WaypointTrajectory, b: WaypointTrajectory) -> dict:
    """Side by side: total time, (1/M) sum int kappa_c^2, arrival times, misses, seconds of two waypoint controls."""
    out = {a.method: a.summary(), b.method: b.summary()}
    out["difference"] = {
        "final_time": float(b.final_time - a.final_time),
        "running_unweighted": float(b.running - a.running),
        "max_miss": float(np.max(b.misses) - np.max(a.misses)),
    }
    return out


def compare_waypoints(model, x0, waypoints, intervals_per_phase: int = 30, kappa_c: float = 1.0, **multiphase_options) -> dict:
    """Both methods on the same data: the off-bang-off control, the multi-phase OCP warm-started from it.

    Returns
    -------
    dict
        ``off_bang_off`` and ``multiphase`` (WaypointTrajectory), ``comparison``
        (:func:`compare_waypoint_methods`), ``summary`` (the comparison plus
        which trajectory is ``chosen``) and ``trajectory``: the multi-phase
        re-simulation when it converged and passes every waypoint, else the
        off-bang-off one.
    """
    a = concatenated_off_bang_off(model, x0, waypoints, kappa_c=kappa_c)
    b = multiphase_waypoints(model, x0, waypoints, intervals_per_phase=intervals_per_phase, warm_start=a, **multiphase_options)
    comparison = compare_waypoint_methods(a, b)
    tol = multiphase_options.get("reach_tolerance", 0.05)
    chosen = b if b.success and np.all(b.misses <= tol) else a
    return {
        "off_bang_off": a,
        "multiphase": b,
        "comparison": comparison,
        "summary": comparison | {"chosen": chosen.method},
        "trajectory": chosen.trajectory,
    }


def figure4(intervals_per_phase: int = 30, **multiphase_options) -> dict:
    """Figure 4 both ways (:func:`compare_waypoints` on :func:`figure4_scenario`)."""
    model, x0, waypoints = figure4_scenario()
    return compare_waypoints(model, x0, waypoints, intervals_per_phase=intervals_per_phase, **multiphase_options)

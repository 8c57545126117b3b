"""State-feedback laws for the simulation (Section 5 of the paper), and what their runs give.

A law gives ``(kappa_p, kappa_c)`` as CasADi expressions of the state for each
of its discrete modes.  A law with more than one mode (hysteresis) also gives a
switch function per mode: the simulation switches to ``next_mode(mode)`` at
the first time the switch function becomes positive, located by bisection.

:func:`feedback_report` reads a simulated run (closest approach of the
barycenter to the target, the running cost up to then, herd radius,
releases).  The paper's feedback experiments (Figures 16--19) are named
problems of :mod:`problems.catalog`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .trajectory import hermite

__all__ = [
    "FeedbackLaw",
    "HerdingFeedback",
    "RELEASE_CIRCUMVENTIONS",
    "herd_radius",
    "run_to_arrival",
    "feedback_report",
]

# Smoothing of the norms in the denominators: the law is undefined where the
# barycenter sits on the target or a driver sits on the barycenter.  There the
# numerator vanishes too, so the guarded law gives kappa_c = 0, and
# |a . b^perp| <= |a| |b| <= sqrt(|a|^2 + g^2) sqrt(|b|^2 + g^2) keeps
# |kappa_c| <= gain everywhere.
_GUARD = 1e-9

# models.simulation caches the integrator of a law under ``id(law)``.  A law
# that is garbage-collected frees its id for the next law, which would then be
# integrated with the stale integrator of the old one (another target, gain
# or thresholds).  Keeping every law alive keeps ids unique; laws are a few
# floats, and the simulator keeps their integrators anyway.
_LIVE_LAWS: list = []

# kappa_c while feedback2 releases: "law" keeps feedback1's (the paper prints kappa_p only),
# "zero" is the paper's release mode (kappa_p = kappa_c = 0).
RELEASE_CIRCUMVENTIONS = ("law", "zero")


def herd_radius(model, x):
    """``max_i |u_ei - u_ec|``, as a CasADi expression (or a float for a numpy state)."""
    import casadi as ca  # here: the laws' settings are read without loading casadi

    L = model.layout
    if isinstance(x, np.ndarray):
        e = L.evader_positions(x)
        return float(np.max(np.linalg.norm(e - e.mean(axis=0), axis=1)))
    e = [x[L.evader_position(i)] for i in range(model.n_evaders)]
    c = sum(e[1:], e[0]) / model.n_evaders
    return ca.mmax(ca.vertcat(*[ca.norm_2(p - c) for p in e]))


class FeedbackLaw:
    """Interface of a feedback law; one mode and no switching by default."""

    n_modes = 1

    def controls(self, model, x, mode: int):  # pragma: no cover - interface
        raise NotImplementedError

    def initial_mode(self, model, x0: np.ndarray) -> int:
        return 0

    def switch_function(self, model, x, mode: int):
        return None

    def next_mode(self, mode: int) -> int:
        return mode

    def evaluate(self, model, x, mode: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The controls at a numeric state: ``(kappa_p, kappa_c)``, arrays of shape (M,)."""
        import casadi as ca  # here: the laws' settings are read without loading casadi

        xs = ca.SX.sym("x", model.n_states)
        kp, kc = self.controls(model, xs, mode)
        fun = ca.Function("controls", [xs], [ca.vec(kp), ca.vec(kc)])
        kp_v, kc_v = fun(np.asarray(x, float).ravel())
        return np.asarray(kp_v).ravel(), np.asarray(kc_v).ravel()


@dataclass(frozen=True)
class HerdingFeedback(FeedbackLaw):
    """The paper's feedback1 (circumvention) with the optional feedback2 (release).

    feedback1, for every driver j::

        kappa_c_j = -gain ((u_f - u_ec) . w_j^perp) / (|u_f - u_ec| |w_j|),   |kappa_c_j| <= gain

    with ``w_j = u_dj - u_ec``; where it is undefined (``u_ec = u_f`` or
    ``u_dj = u_ec``) it is 0.

    feedback2 (``release = (upper, lower)``): mode 0 pursues (kappa_p =
    ``kappa_p``); when the herd radius ``max_i |u_ei - u_ec|`` rises above
    ``upper`` the drivers release (mode 1, kappa_p = 0) until it falls below
    ``lower``.

    What kappa_c does during the release (``release_circumvention``): the
    paper's feedback2 prints kappa_p only, so with "law" (the default) kappa_c
    stays that of feedback1 throughout.  Its text introduces the release "as
    in the release mode", which the paper defines as kappa_p = kappa_c = 0:
    "zero" reads it so, and sets kappa_c = 0 while released (in pursuit
    kappa_c is the law's in both readings).

    Parameters
    ----------
    target : (2,) sequence, u_f
    gain : float, kappa_bar_c >= 0
    release : (upper, lower) or None, thresholds on the herd radius, 0 < lower < upper
    kappa_p : float, the pursuit control outside release
    release_circumvention : {"law", "zero"}, kappa_c while released (feedback1's, or 0)
    """

    target: Sequence[float]
    gain: float = 3.0
    release: tuple[float, float] | None = None
    kappa_p: float = 1.0
    release_circumvention: str = "law"

    def __post_init__(self):
        target = np.asarray(self.target, dtype=float).ravel()
        if target.shape != (2,) or not np.all(np.isfinite(target)):
            raise ValueError(f"feedback target must be two finite numbers [x, y] (got {np.asarray(self.target).tolist()})")
        object.__setattr__(self, "target", (float(target[0]), float(target[1])))
        if not np.isfinite(self.gain) or self.gain < 0:
            raise ValueError(f"feedback gain must be a finite number >= 0 (got {self.gain})")
        if not np.isfinite(self.kappa_p):
            raise ValueError(f"feedback kappa_p must be finite (got {self.kappa_p})")
        if self.release is not None:
            upper, lower = self.release
            if not (0 < lower < upper):
                raise ValueError(f"feedback release thresholds must satisfy 0 < lower < upper (got upper={upper}, lower={lower})")
            object.__setattr__(self, "release", (float(upper), float(lower)))
        if self.release_circumvention not in RELEASE_CIRCUMVENTIONS:
            raise ValueError(f"feedback release_circumvention must be one of {', '.join(repr(v) for v in RELEASE_CIRCUMVENTIONS)} "
                             f"(got {self.release_circumvention!r})")
        _LIVE_LAWS.append(self)

    @property
    def n_modes(self) -> int:
        return 1 if self.release is None else 2

    def controls(self, model, x, mode):
        import casadi as ca  # here: the laws' settings are read without loading casadi

        L = model.layout
        e = [x[L.evader_position(i)] for i in range(model.n_evaders)]
        c = sum(e[1:], e[0]) / model.n_evaders
        to_target = ca.DM(self.target) - c
        dist_target = ca.sqrt(ca.sumsqr(to_target) + _GUARD**2)
        kc = []
        for j in range(model.n_drivers):
            w = x[L.driver_position(j)] - c
            w_perp = ca.vertcat(-w[1], w[0])
            kc.append(-self.gain * ca.dot(to_target, w_perp) / (dist_target * ca.sqrt(ca.sumsqr(w) + _GUARD**2)))
        kp_value = 0.0 if mode == 1 else self.kappa_p
        if mode == 1 and self.release_circumvention == "zero":
            return ca.DM.zeros(model.n_drivers), ca.DM.zeros(model.n_drivers)
        return ca.DM.ones(model.n_drivers) * kp_value, ca.vertcat(*kc)

    def initial_mode(self, model, x0):
        if self.release is not None and herd_radius(model, np.asarray(x0)) > self.release[0]:
            return 1
        return 0

    def switch_function(self, model, x, mode):
        if self.release is None:
            return None
        upper, lower = self.release
        radius = herd_radius(model, x)
        return radius - upper if mode == 0 else lower - radius

    def next_mode(self, mode):
        return 1 - mode if self.release is not None else mode


# ---------------------------------------------------------------------------
# Reading a run


def _evaders_at(traj, t_star) -> np.ndarray:
    """(N, 2) evader positions at ``t_star``, by cubic Hermite interpolation between the rows."""
    t = np.asarray(traj.times, float)
    L = traj.layout
    k = int(np.clip(np.searchsorted(t, t_star, side="right") - 1, 0, len(t) - 2))
    h = t[k + 1] - t[k]
    p, v = L.evader_positions(traj.states[k : k + 2]), L.evader_velocities(traj.states[k : k + 2])
    if h <= 0:
        return p[0].copy()
    return hermite(p[0], p[1], v[0], v[1], h, float(np.clip(t_star - t[k], 0.0, h)))


def _release_count(traj, until=np.inf) -> int:
    """Number of times the drivers enter release: events into mode 1, plus a release from t = 0."""
    n = sum(1 for t, mode in traj.events if mode == 1 and t <= until)
    if len(traj.kappa_p) and np.all(traj.kappa_p[0] == 0) and not any(t == traj.times[0] for t, _ in traj.events):
        n += 1
    return int(n)


def feedback_report(traj, target, reach_tolerance: float = 0.05, radius_threshold: float = 0.3) -> dict:
    """What a (feedback) run gives: closest approach, cost up to then, herd radius, releases.

    The closest approach is gbr's one rule, :meth:`models.Trajectory.closest_approach`:
    the first pass of the barycenter within ``reach_tolerance`` of the target,
    else the nearest point of the whole run.

    Parameters
    ----------
    traj : Trajectory (from :func:`models.simulate`; ``running_integral`` is used when present)
    target : (2,) array, u_f
    reach_tolerance : float, what counts as a pass
    radius_threshold : float, for ``first_radius_exceeds`` (the paper's 0.3)

    Returns
    -------
    dict
        ``t_closest``, ``distance`` (of the barycenter to the target then),
        ``reached`` (distance <= tolerance), ``first_pass`` (a pass within the
        tolerance was found; otherwise the nearest point of the run),
        ``running`` ((1/M) sum_j int_0^t_closest kappa_c_j^2 dt),
        ``evaders_at_closest`` ((N, 2) list) and ``evader_miss`` (largest
        evader distance to the target then), ``max_abs_kappa_c``, ``max_herd_radius``,
        ``releases`` (up to t_closest), and over the whole run
        ``max_abs_kappa_c_run``, ``max_herd_radius_run``, ``releases_run``,
        ``running_run``, ``first_radius_exceeds`` (first time the herd radius
        exceeds ``radius_threshold``, None if never), ``global_closest``
        {``t``, ``distance``}, ``t_end``, ``events`` [(t, mode), ...].
    """
    target = np.asarray(target, dtype=float).ravel()
    t = np.asarray(traj.times, float)
    approach = traj.closest_approach(target, reach_tolerance)
    t_star, dist = approach["time"], approach["distance"]
    nearest = traj.closest_approach(target, 0.0)  # no pass is within 0: the nearest point of the run

    radius = traj.herd_radius()
    upto = t <= t_star + 1e-12
    evaders = _evaders_at(traj, t_star)
    first_exceeds = traj.first_radius_exceeds(radius_threshold)

    return {
        "t_closest": float(t_star),
        "distance": float(dist),
        "reached": bool(dist <= reach_tolerance),
        "first_pass": approach["first_pass"],
        "running": traj.running_cost(until=t_star),
        "evaders_at_closest": evaders.tolist(),
        "evader_miss": float(np.max(np.linalg.norm(evaders - target, axis=1))),
        "max_abs_kappa_c": float(np.max(np.abs(traj.kappa_c[upto]))),
        "max_herd_radius": float(np.max(radius[upto])),
        "releases": _release_count(traj, until=t_star),
        "max_abs_kappa_c_run": float(np.max(np.abs(traj.kappa_c))),
        "max_herd_radius_run": float(np.max(radius)),
        "releases_run": _release_count(traj),
        "running_run": float(traj.running_cost()),
        "first_radius_exceeds": first_exceeds,
        "global_closest": {"t": nearest["time"], "distance": nearest["distance"]},
        "t_end": float(t[-1]),
        "events": [(float(te), int(m)) for te, m in traj.events],
    }


def run_to_arrival(model, x0, schedule, cap: float, target, tolerance: float, samples: int = 1001, quadrature=None):
    """A (feedback) run until its arrival -- the barycenter's first pass within ``tolerance`` of ``target``
    (:meth:`models.Trajectory.closest_approach`, gbr's one rule) -- or until ``cap`` when it never arrives:
    ``(trajectory ending there, closest approach)``.  A probe run to the cap finds the arrival; the run is then simulated
    to it, so its last row is the arrival's state (and its ``quadrature``'s integral up to it)."""
    from .simulation import simulate

    probe = simulate(model, x0, schedule, cap, samples=samples)
    approach = probe.closest_approach(target, tolerance)
    end = approach["time"] if approach["first_pass"] else float(cap)
    if end <= 0:  # arrived at the start: nothing to run
        end = float(probe.times[1])
    traj = probe if end >= cap and quadrature is None else simulate(model, x0, schedule, end, samples=samples, quadrature=quadrature)
    return traj, approach

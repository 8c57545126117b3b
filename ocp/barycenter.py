"""A warm start that solves: the herd replaced by its barycenter (or a few representatives).

It sits above :mod:`ocp.engine`, since it runs a solve of its own; the plain warm starts
(:mod:`ocp.warmstart`) only simulate.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from models import HerdingModel, PiecewiseSchedule

from .engine import solve_problem
from .methods import DirectCollocation
from .options import SolverOptions
from .tuning import problem_defaults
from .warmstart import ConstantWarmStart, WarmStart, WarmStartError, final_time_in_bounds

__all__ = ["BarycenterWarmStart", "herd_clusters"]


@dataclass(frozen=True)
class BarycenterWarmStart(WarmStart):
    """The optimal controls of the same problem with the herd replaced by one evader at its barycenter.

    A herd of N evaders close together moves much like one evader at its
    barycenter; that M x 1 problem is cheap, and its controls, simulated with
    the whole herd, give a warm start that already pushes the herd to the
    target (from constant controls IPOPT stalls on herds).

    With ``representatives = n > 1`` the herd is replaced by n evaders instead,
    one at the mean of each cluster of the initial herd (k-means on the
    initial positions, :func:`herd_clusters`), and that M x n problem is solved
    from the barycenter's controls.  An option, not the default: the iterations
    it saves on the whole herd did not pay for the reduced solve
    (results/tuning.md); the reduced problem wants K >= 50.

    Parameters
    ----------
    intervals : int
        K of the reduced problems (second-order Radau collocation, d = 3).
    kappa_c : float
        The constant kappa_c that warm-starts the one-evader problem (kappa_p at its upper bound).
    representatives : int
        n, the evaders of the reduced problem (1: the barycenter); fewer than the herd's N.
    """

    intervals: int = 25
    kappa_c: float = 0.0
    representatives: int = 1
    kind = "barycenter"

    def __post_init__(self):
        if int(self.intervals) < 1:
            raise WarmStartError(f"barycenter warm start: intervals = {self.intervals} must be >= 1")
        if int(self.representatives) < 1:
            raise WarmStartError(f"barycenter warm start: representatives = {self.representatives} must be >= 1")

    def describe(self) -> dict:
        out = {"kind": self.kind, "intervals": int(self.intervals), "kappa_c": float(self.kappa_c)}
        if int(self.representatives) > 1:
            out["representatives"] = int(self.representatives)
        return out

    def reduced_problem(self, problem):
        """The problem with the herd replaced by ``representatives`` evaders at its clusters' means (position, velocity, friction)."""
        model = problem.model
        L = model.layout
        x0 = problem.x0
        n = int(self.representatives)
        if n > 1 and n >= model.n_evaders:
            raise WarmStartError(f"barycenter warm start: representatives = {n} is not fewer than the herd's {model.n_evaders} evaders; "
                                 f"use fewer (or the warm start of your choice for the whole herd)")
        P, V = L.evader_positions(x0), L.evader_velocities(x0)
        labels = herd_clusters(P, n)
        n = int(labels.max()) + 1
        members = [labels == j for j in range(n)]
        friction = np.asarray(model.evader_friction)
        reduced = HerdingModel(model.n_drivers, n, model.kernels, model.driver_friction,
                               tuple(float(friction[m].mean()) for m in members) if n > 1 else float(friction.mean()), model.flocking,
                               driver_repulsion=model.driver_repulsion)
        x1 = reduced.layout.pack(L.driver_positions(x0), np.array([P[m].mean(axis=0) for m in members]),
                                 L.driver_velocities(x0), np.array([V[m].mean(axis=0) for m in members]))
        suffix = "-barycenter" if n == 1 else f"-{n}-representatives"
        return replace(problem, model=reduced, x0=x1, name=problem.name + suffix)

    def initial(self, problem):
        if problem.model.n_evaders == 1:
            return ConstantWarmStart(self.kappa_c, None if problem.horizon.free else problem.horizon.final_time).initial(problem)
        reduced = self.reduced_problem(problem)
        # The representatives' problem starts from its own barycenter's controls, the barycenter's from constant ones.
        start = replace(self, representatives=1)
        sol = solve_problem(reduced, DirectCollocation(int(self.intervals)), start, SolverOptions(max_iter=500), problem_defaults(reduced))
        if not sol.success:
            warnings.warn(f"barycenter warm start: the reduced {reduced.model.n_drivers} x {reduced.model.n_evaders} problem ended with {sol.status}; "
                          f"its last iterate is used (more intervals help: K = {self.intervals} now)", RuntimeWarning, stacklevel=2)
        schedule = PiecewiseSchedule(sol.times, sol.kappa_p[:-1].T, sol.kappa_c[:-1].T)
        return final_time_in_bounds(problem, float(sol.times[-1]), "barycenter warm start"), schedule


def herd_clusters(positions: np.ndarray, n: int, max_rounds: int = 100) -> np.ndarray:
    """Labels 0..m-1 of a k-means partition of ``positions`` (N, 2) into m <= n clusters, the same for the same herd.

    Deterministic: the first centre is the evader nearest the barycenter, each
    next one the evader farthest from the centres so far; then Lloyd's rounds
    until no label changes.  A cluster that loses all its evaders is dropped
    (m < n; rare: it needs ties between centres).
    """
    P = np.asarray(positions, float)
    centres = [int(np.argmin(np.sum((P - P.mean(axis=0)) ** 2, axis=1)))]
    for _ in range(n - 1):
        nearest = np.min(np.sum((P[:, None, :] - P[centres][None, :, :]) ** 2, axis=2), axis=1)
        centres.append(int(np.argmax(nearest)))
    C = P[centres].copy()
    labels = np.full(len(P), -1)
    for _ in range(max_rounds):
        new = np.argmin(np.sum((P[:, None, :] - C[None, :, :]) ** 2, axis=2), axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
        C = np.array([P[labels == j].mean(axis=0) if np.any(labels == j) else C[j] for j in range(n)])
    return np.unique(labels, return_inverse=True)[1]

"""The M-driver / N-evader guidance-by-repulsion model as CasADi expressions.

State layout (used everywhere in gbr, and by ``trajectory.csv``): agent by
agent, drivers before evaders, each agent's position before its velocity::

    x = [d1_x, d1_y, d1_vx, d1_vy, ..., dM_vy, e1_x, e1_y, e1_vx, e1_vy, ..., eN_vy]

so ``x`` has ``4 (M + N)`` entries.  Controls are ``kappa_p`` and ``kappa_c``,
one entry per driver.

Equations (Ko & Zuazua, eq. (GBR_general)), with ``u_ec`` the evaders'
barycenter, ``w_j = u_dj - u_ec`` and ``(a, b)^perp = (-b, a)``::

    u_dj'' = -kappa_p_j f_d(|w_j|) w_j + kappa_c_j w_j^perp
             - (1/M) sum_{l != j} psi_d(|u_dl - u_dj|) (u_dl - u_dj) - nu_dj u_dj'
    u_ei'' = -(1/M) sum_j f_e(|u_dj - u_ei|) (u_dj - u_ei)
             + (1/N) sum_{k != i} psi_e(|u_ek - u_ei|) (u_ek - u_ei) - nu_ei u_ei'

Sign of the flocking term: the paper's equation prints ``-(1/N) sum psi_e``,
but its own description of psi_e (attractive at long range, repulsive at short
range, "the evaders flock but keep a positive distance") needs ``+``; with
``-`` the herd explodes.  gbr uses ``+``.  The driver--driver term keeps the
equation's ``-``, which is the repulsive one for ``psi_d > 0``.

The driver--driver term is divided by M as the equation prints it (``driver_repulsion =
"mean"``, the default).  ``driver_repulsion = "sum"`` drops the 1/M: each pair of drivers repels
M times more strongly (twice with two drivers), which is one way to read the paper's Figure 19,
whose drivers stay "separated in the perpendicular direction toward the target".
"""

from __future__ import annotations

import weakref

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .analysis import stability_bound
from .kernels import KO_ZUAZUA_2020, KernelSet

__all__ = ["HerdingModel", "StateLayout", "StartConflict", "start_conflict", "MIN_START_DISTANCE", "DRIVER_REPULSIONS"]

# How the driver--driver repulsion is scaled: "mean" divides the sum over the other drivers by M
# (the paper's equation), "sum" does not.
DRIVER_REPULSIONS = ("mean", "sum")


@dataclass(frozen=True)
class StateLayout:
    """Where each agent's position and velocity sit in the state vector."""

    n_drivers: int
    n_evaders: int

    @property
    def n_agents(self) -> int:
        return self.n_drivers + self.n_evaders

    @property
    def n_states(self) -> int:
        return 4 * self.n_agents

    def position(self, agent: int) -> slice:
        return slice(4 * agent, 4 * agent + 2)

    def velocity(self, agent: int) -> slice:
        return slice(4 * agent + 2, 4 * agent + 4)

    def driver_position(self, j: int) -> slice:
        return self.position(j)

    def driver_velocity(self, j: int) -> slice:
        return self.velocity(j)

    def evader_position(self, i: int) -> slice:
        return self.position(self.n_drivers + i)

    def evader_velocity(self, i: int) -> slice:
        return self.velocity(self.n_drivers + i)

    def state_names(self) -> list[str]:
        """Column names of the state, as in ``trajectory.csv``."""
        names = []
        for kind, count in (("driver", self.n_drivers), ("evader", self.n_evaders)):
            for a in range(1, count + 1):
                names += [f"{kind}{a}_x", f"{kind}{a}_y", f"{kind}{a}_vx", f"{kind}{a}_vy"]
        return names

    # numpy views: arrays of shape (..., n_states) -> (..., count, 2)
    def driver_positions(self, x: np.ndarray) -> np.ndarray:
        return self._agents(x)[..., : self.n_drivers, 0:2]

    def driver_velocities(self, x: np.ndarray) -> np.ndarray:
        return self._agents(x)[..., : self.n_drivers, 2:4]

    def evader_positions(self, x: np.ndarray) -> np.ndarray:
        return self._agents(x)[..., self.n_drivers :, 0:2]

    def evader_velocities(self, x: np.ndarray) -> np.ndarray:
        return self._agents(x)[..., self.n_drivers :, 2:4]

    def positions(self, x: np.ndarray) -> np.ndarray:
        """Every agent's position, drivers first: (..., M + N, 2)."""
        return self._agents(x)[..., :, 0:2]

    def velocities(self, x: np.ndarray) -> np.ndarray:
        """Every agent's velocity, drivers first: (..., M + N, 2)."""
        return self._agents(x)[..., :, 2:4]

    def position_gap(self, a: np.ndarray, b: np.ndarray) -> float:
        """Largest distance between any agent's position in states ``a`` and in states ``b``."""
        return float(np.max(np.linalg.norm(self.positions(a) - self.positions(b), axis=-1)))

    def position_rows(self) -> np.ndarray:
        """Indices of the position entries in the state, agent by agent (x then y)."""
        return np.concatenate([np.arange(self.n_states)[self.position(a)] for a in range(self.n_agents)])

    def velocity_rows(self) -> np.ndarray:
        """Indices of the velocity entries in the state, agent by agent (x then y)."""
        return np.concatenate([np.arange(self.n_states)[self.velocity(a)] for a in range(self.n_agents)])

    def _agents(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return x.reshape(x.shape[:-1] + (self.n_agents, 4))

    def pack(self, driver_positions, evader_positions, driver_velocities=None, evader_velocities=None) -> np.ndarray:
        """Build a state vector from ``(M, 2)`` and ``(N, 2)`` arrays (velocities zero by default)."""
        dp = np.asarray(driver_positions, dtype=float).reshape(self.n_drivers, 2)
        ep = np.asarray(evader_positions, dtype=float).reshape(self.n_evaders, 2)
        dv = np.zeros_like(dp) if driver_velocities is None else np.asarray(driver_velocities, float).reshape(dp.shape)
        ev = np.zeros_like(ep) if evader_velocities is None else np.asarray(evader_velocities, float).reshape(ep.shape)
        agents = np.concatenate([np.hstack([dp, dv]), np.hstack([ep, ev])])
        return agents.reshape(-1)


def _perp(v):
    import casadi as ca

    return ca.vertcat(-v[1], v[0])


def _as_friction(value, count: int, what: str) -> tuple[float, ...]:
    values = np.broadcast_to(np.asarray(value, dtype=float), (count,)) if np.ndim(value) == 0 else np.asarray(value, float)
    if values.shape != (count,):
        raise ValueError(f"{what} friction: expected one number or {count} numbers, got {values.size}")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{what} friction must be finite")
    if np.any(values < 0):
        raise ValueError(f"{what} friction must be >= 0 (got {values.min():g}): friction is a damping coefficient")
    return tuple(float(v) for v in values)


@dataclass(frozen=True)
class HerdingModel:
    """M drivers steering N evaders by repulsion.

    Parameters
    ----------
    n_drivers, n_evaders : int
        M >= 1 and N >= 1.
    kernels : KernelSet
        The interaction kernels (default: the paper's, ``ko-zuazua-2020``).
    driver_friction, evader_friction : float or sequence of float
        Friction nu per agent (>= 0); one number applies to all.
    flocking : bool
        If False, psi_e = 0 (the evaders do not interact).
    driver_repulsion : {"mean", "sum"}
        The driver--driver term ``-(1/M) sum_{l != j} psi_d (u_dl - u_dj)`` as the paper's
        equation prints it ("mean", the default), or without the 1/M ("sum").  Nothing changes
        with one driver.
    """

    n_drivers: int
    n_evaders: int
    kernels: KernelSet = KO_ZUAZUA_2020
    driver_friction: float | Sequence[float] = 2.0
    evader_friction: float | Sequence[float] = 2.0
    flocking: bool = True
    driver_repulsion: str = "mean"
    layout: StateLayout = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for what, n in (("drivers", self.n_drivers), ("evaders", self.n_evaders)):
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
                raise ValueError(f"number of {what} must be an integer >= 1 (got {n!r})")
        if self.driver_repulsion not in DRIVER_REPULSIONS:
            raise ValueError(f"driver_repulsion must be one of {', '.join(repr(v) for v in DRIVER_REPULSIONS)} (got {self.driver_repulsion!r})")
        object.__setattr__(self, "driver_friction", _as_friction(self.driver_friction, self.n_drivers, "driver"))
        object.__setattr__(self, "evader_friction", _as_friction(self.evader_friction, self.n_evaders, "evader"))
        object.__setattr__(self, "layout", StateLayout(int(self.n_drivers), int(self.n_evaders)))

    @property
    def n_states(self) -> int:
        return self.layout.n_states

    @property
    def n_controls(self) -> int:
        """Number of scalar controls: kappa_p and kappa_c per driver."""
        return 2 * self.n_drivers

    def rhs(self, x, kappa_p, kappa_c):
        """State derivative as a CasADi expression (SX or MX), shape ``(n_states, 1)``."""
        import casadi as ca  # here, not at the top: the model's settings are read without loading casadi

        M, N, L, k = self.n_drivers, self.n_evaders, self.layout, self.kernels
        d_pos = [x[L.driver_position(j)] for j in range(M)]
        d_vel = [x[L.driver_velocity(j)] for j in range(M)]
        e_pos = [x[L.evader_position(i)] for i in range(N)]
        e_vel = [x[L.evader_velocity(i)] for i in range(N)]
        barycenter = sum(e_pos[1:], e_pos[0]) / N

        d_acc = []
        for j in range(M):
            w = d_pos[j] - barycenter
            r = ca.norm_2(w)
            d_acc.append(-kappa_p[j] * k.f_d(r) * w + kappa_c[j] * _perp(w) - self.driver_friction[j] * d_vel[j])
        # Driver--driver repulsion, each pair once (the force is antisymmetric); divided by M unless "sum".
        share = M if self.driver_repulsion == "mean" else 1
        for j in range(M):
            for l in range(j + 1, M):
                diff = d_pos[l] - d_pos[j]
                force = k.psi_d(ca.norm_2(diff)) * diff / share
                d_acc[j] = d_acc[j] - force
                d_acc[l] = d_acc[l] + force

        e_acc = []
        for i in range(N):
            flee = 0
            for j in range(M):
                diff = d_pos[j] - e_pos[i]
                flee = flee + k.f_e(ca.norm_2(diff)) * diff
            e_acc.append(-flee / M - self.evader_friction[i] * e_vel[i])
        if self.flocking:
            for i in range(N):
                for m in range(i + 1, N):
                    diff = e_pos[m] - e_pos[i]
                    force = k.psi_e(ca.norm_2(diff)) * diff / N
                    e_acc[i] = e_acc[i] + force
                    e_acc[m] = e_acc[m] - force

        parts = [ca.vertcat(d_vel[j], d_acc[j]) for j in range(M)]
        parts += [ca.vertcat(e_vel[i], e_acc[i]) for i in range(N)]
        return ca.vertcat(*parts)

    def stability_bound(self, kappa_p: float = 1.0) -> float:
        """Theorem 2.1's bound ``nu sqrt(kappa_p gamma_m)`` with the smallest friction of any agent:
        a constant kappa_c at or above it does not settle into a rotation."""
        return stability_bound(self.kernels, min(self.driver_friction + self.evader_friction), kappa_p)

    def function(self) -> "ca.Function":
        """``herding(x, kappa_p, kappa_c) -> xdot`` as an SX ``casadi.Function``."""
        return _cached_function(self)

    def symbols(self):
        """Fresh SX symbols ``(x, kappa_p, kappa_c)`` of the right sizes."""
        import casadi as ca

        return ca.SX.sym("x", self.n_states), ca.SX.sym("kappa_p", self.n_drivers), ca.SX.sym("kappa_c", self.n_drivers)

    def initial_state(self, drivers, evaders, driver_velocities=None, evader_velocities=None) -> np.ndarray:
        """Pack and check initial positions: no two agents may start where a kernel is singular (:func:`start_conflict`)."""
        x0 = self.layout.pack(drivers, evaders, driver_velocities, evader_velocities)
        if not np.all(np.isfinite(x0)):
            raise ValueError("initial state has non-finite entries: give finite positions and velocities")
        dp, ep = self.layout.driver_positions(x0), self.layout.evader_positions(x0)
        conflict = start_conflict(dp, ep, self.flocking)
        if conflict is not None:
            raise ValueError(conflict.describe(dp, ep))
        return x0


@dataclass(frozen=True)
class StartConflict:
    """Two agents that start closer than :data:`MIN_START_DISTANCE`, where a kernel is singular.

    ``agents`` is "driver-evader" (driver ``first`` on evader ``second``), "drivers" or
    "evaders" (agents ``first`` < ``second`` of that kind); indices from 0.
    """

    agents: str
    first: int
    second: int
    distance: float

    @property
    def kernel(self) -> str:
        return {"driver-evader": "f_e", "drivers": "psi_d", "evaders": "psi_e"}[self.agents]

    def describe(self, driver_positions, evader_positions) -> str:
        a, b = self.first + 1, self.second + 1
        if self.agents == "driver-evader":
            where = np.asarray(driver_positions, float)[self.first].tolist()
            return f"driver {a} starts on evader {b} at {where}: f_e is singular there; move one of them"
        what = "drivers" if self.agents == "drivers" else "evaders"
        return f"{what} {a} and {b} start at the same position: {self.kernel} is singular there; move one of them"


# Closer than this, two agents count as one point: the kernels 1/r^k are singular at 0.
MIN_START_DISTANCE = 1e-9


def start_conflict(driver_positions, evader_positions, flocking: bool = True) -> StartConflict | None:
    """The closest pair of agents that start on each other (f_e between a driver and an evader, psi_d between
    drivers, psi_e between flocking evaders), or None.  The one check of start positions in gbr."""
    dp = np.asarray(driver_positions, float).reshape(-1, 2)
    ep = np.asarray(evader_positions, float).reshape(-1, 2)
    gaps = np.linalg.norm(dp[:, None, :] - ep[None, :, :], axis=-1)
    j, i = np.unravel_index(np.argmin(gaps), gaps.shape)
    if gaps[j, i] < MIN_START_DISTANCE:
        return StartConflict("driver-evader", int(j), int(i), float(gaps[j, i]))
    for agents, P, check in (("drivers", dp, True), ("evaders", ep, flocking)):
        if check and len(P) > 1:
            d = np.linalg.norm(P[:, None] - P[None, :], axis=-1) + np.diag(np.full(len(P), np.inf))
            a, b = np.unravel_index(np.argmin(d), d.shape)
            if d[a, b] < MIN_START_DISTANCE:
                return StartConflict(agents, int(min(a, b)), int(max(a, b)), float(d[a, b]))
    return None


# Models are frozen; building the expression graph is the expensive part for
# large herds, so each live model keeps its Function (dropped with the model).
_FUNCTION_CACHE: "weakref.WeakKeyDictionary[HerdingModel, ca.Function]" = weakref.WeakKeyDictionary()


def _cached_function(model: HerdingModel) -> "ca.Function":
    fun = _FUNCTION_CACHE.get(model)
    if fun is None:
        import casadi as ca

        x, kp, kc = model.symbols()
        fun = ca.Function("herding", [x, kp, kc], [model.rhs(x, kp, kc)], ["x", "kappa_p", "kappa_c"], ["xdot"])
        _FUNCTION_CACHE[model] = fun
    return fun

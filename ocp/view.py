"""The agents and controls at one time, by name: what cost terms and constraints are written in.

A :class:`View` wraps one state vector ``x`` (CasADi SX or MX, or numbers) and the controls acting at
that time, and names its parts: each driver's and evader's position and velocity, the evaders'
barycenter, distances between agents.  gbr's own cost terms (:mod:`ocp.costs`) are written in it,
and so are a user's terms and constraints (:mod:`ocp.terms`), so that both read the state the same way
whatever its layout (``models.StateLayout``: drivers before evaders, ``[x, y, vx, vy]`` each).
"""

from __future__ import annotations

__all__ = ["View"]


class View:
    """The state ``x`` and controls ``kappa_p``, ``kappa_c`` (M entries each) of one time ``t`` of ``model``, by name.

    Positions and velocities are 2-vectors (CasADi column vectors when ``x`` is symbolic).  ``t`` is the
    time (None where the term may not depend on it).  Distances are Euclidean; ``squared_distance`` is
    smooth everywhere, ``distance`` everywhere but where two points meet.
    """

    def __init__(self, model, x, kappa_p=None, kappa_c=None, t=None):
        self.model, self.x, self.kappa_p, self.kappa_c, self.t = model, x, kappa_p, kappa_c, t
        self._layout = model.layout

    @property
    def n_drivers(self) -> int:
        return self.model.n_drivers

    @property
    def n_evaders(self) -> int:
        return self.model.n_evaders

    def driver_position(self, j: int):
        return self.x[self._layout.driver_position(j)]

    def driver_velocity(self, j: int):
        return self.x[self._layout.driver_velocity(j)]

    def evader_position(self, i: int):
        return self.x[self._layout.evader_position(i)]

    def evader_velocity(self, i: int):
        return self.x[self._layout.evader_velocity(i)]

    @property
    def driver_positions(self) -> list:
        return [self.driver_position(j) for j in range(self.n_drivers)]

    @property
    def driver_velocities(self) -> list:
        return [self.driver_velocity(j) for j in range(self.n_drivers)]

    @property
    def evader_positions(self) -> list:
        return [self.evader_position(i) for i in range(self.n_evaders)]

    @property
    def evader_velocities(self) -> list:
        return [self.evader_velocity(i) for i in range(self.n_evaders)]

    @property
    def barycenter(self):
        """u_ec, the evaders' mean position."""
        points = self.evader_positions
        return sum(points[1:], points[0]) / self.n_evaders

    @staticmethod
    def squared_distance(p, q):
        d = p - q
        return d[0] * d[0] + d[1] * d[1]

    @classmethod
    def distance(cls, p, q):
        return cls.squared_distance(p, q) ** 0.5

    def mean_square_distance(self, points, point):
        """(1/n) sum_k |points[k] - point|^2."""
        return sum(self.squared_distance(p, point) for p in points) / len(points)

    def evader_pairs(self) -> list:
        """``[(i, k), ...]``, each pair of evaders once (i < k)."""
        return [(i, k) for i in range(self.n_evaders) for k in range(i + 1, self.n_evaders)]

    def evader_distance(self, i: int, k: int):
        return self.distance(self.evader_position(i), self.evader_position(k))

    def driver_evader_distance(self, j: int, i: int):
        return self.distance(self.driver_position(j), self.evader_position(i))

    def squared_spread(self) -> list:
        """|u_ei - u_ec|^2 for each evader: the herd's radius max_i |u_ei - u_ec| is the largest root."""
        c = self.barycenter
        return [self.squared_distance(p, c) for p in self.evader_positions]

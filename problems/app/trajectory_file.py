"""A ``trajectory.csv`` that gbr wrote, read back into arrays: the one reader of the app layer.

The columns (docs/outputs.md) are ``t``, each agent's ``x, y, vx, vy`` (drivers first: ``driver1_x`` ...,
then ``evader1_x`` ...), then ``kappa_p1..M`` and ``kappa_c1..M``; the numbers of drivers and evaders are
read from the agent columns.  :func:`models.read_trajectory_csv` reads the text; this adds the layout.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from models.trajectory import read_trajectory_csv

__all__ = ["TrajectoryFile", "read_trajectory"]

_AGENT_COLUMN = re.compile(r"^(driver|evader)(\d+)_x$")
_FIX = "give a trajectory.csv that gbr wrote"


@dataclass(frozen=True)
class TrajectoryFile:
    """The arrays of a trajectory.csv: ``times`` (n,), ``states`` (n, 4 (M + N)) in gbr's state order,
    ``kappa_p`` and ``kappa_c`` (n, M)."""

    n_drivers: int
    n_evaders: int
    times: np.ndarray
    states: np.ndarray
    kappa_p: np.ndarray
    kappa_c: np.ndarray

    def trajectory(self):
        """A :class:`models.Trajectory` of these rows, on the paper's model of this size (for its herd radius and
        positions; it cannot re-simulate)."""
        from models import HerdingModel, Trajectory

        return Trajectory(self.times, self.states, self.kappa_p, self.kappa_c, HerdingModel(self.n_drivers, self.n_evaders))


def read_trajectory(path) -> TrajectoryFile:
    """Read the trajectory.csv at ``path``; ValueError, naming the file and the fix, when it is not one gbr wrote
    (no agent columns, a missing column, times that do not increase)."""
    columns = read_trajectory_csv(path)
    counts = {"driver": 0, "evader": 0}
    for name in columns:
        m = _AGENT_COLUMN.match(name)
        if m:
            counts[m[1]] = max(counts[m[1]], int(m[2]))
    M, N = counts["driver"], counts["evader"]
    if M < 1 or N < 1:
        raise ValueError(f"{path}: has no driver1_x or no evader1_x column; {_FIX}")
    names = [f"{role}{k}_{q}" for role, n in (("driver", M), ("evader", N)) for k in range(1, n + 1) for q in ("x", "y", "vx", "vy")]
    names += [f"kappa_p{j}" for j in range(1, M + 1)] + [f"kappa_c{j}" for j in range(1, M + 1)]
    missing = next((n for n in names if n not in columns), None)
    if missing is not None:
        raise ValueError(f"{path}: has no column {missing}; {_FIX}")
    t = columns["t"]
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{path}: its times t do not increase strictly; {_FIX}")
    states = np.column_stack([columns[n] for n in names[:4 * (M + N)]])
    kappa_p = np.column_stack([columns[f"kappa_p{j}"] for j in range(1, M + 1)])
    kappa_c = np.column_stack([columns[f"kappa_c{j}"] for j in range(1, M + 1)])
    return TrajectoryFile(M, N, t, states, kappa_p, kappa_c)

"""Trajectories: states and controls on a time grid, and their CSV form."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Trajectory", "csv_header", "write_trajectory_csv", "read_trajectory_csv", "atomic_write_text", "miss", "final_error"]


def miss(evaders, target) -> float:
    """Largest evader distance to ``target``; ``evaders`` (N, 2)."""
    return float(np.max(np.linalg.norm(np.asarray(evaders, float) - np.asarray(target, float), axis=1)))


def final_error(evaders, target) -> float:
    """(1/N) sum_i |u_ei - u_f|^2 over ``evaders`` (N, 2): OCP0's terminal term, the paper's "final position error"."""
    return float(np.mean(np.sum((np.asarray(evaders, float) - np.asarray(target, float)) ** 2, axis=1)))


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename.

    An interrupted run leaves either the old file or the new one, never half of one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def csv_header(layout) -> list[str]:
    """Column names of ``trajectory.csv`` (DESIGN.md section 3)."""
    M = layout.n_drivers
    return ["t"] + layout.state_names() + [f"kappa_p{j}" for j in range(1, M + 1)] + [f"kappa_c{j}" for j in range(1, M + 1)]


def write_trajectory_csv(path, layout, times, states, kappa_p, kappa_c) -> None:
    """Write ``trajectory.csv``: one row per time, columns as in :func:`csv_header`."""
    data = np.column_stack([np.asarray(times, float), np.asarray(states, float), np.asarray(kappa_p, float), np.asarray(kappa_c, float)])
    lines = [",".join(csv_header(layout))]
    lines += [",".join(repr(float(v)) for v in row) for row in data]
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_trajectory_csv(path) -> dict[str, np.ndarray]:
    """Read a ``trajectory.csv`` into a dict of columns (the inverse of :func:`write_trajectory_csv`)."""
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, k] for k, name in enumerate(header)}


@dataclass
class Trajectory:
    """States and controls of the herd on a time grid.

    Attributes
    ----------
    times : (n,) array, physical time
    states : (n, 4 (M + N)) array, layout of :class:`models.herding.StateLayout`
    kappa_p, kappa_c : (n, M) arrays; row k holds the control acting on ``[t_k, t_{k+1})``
    model : HerdingModel
    resample : callable or None
        ``resample(times) -> Trajectory`` re-simulates on another grid, where the
        trajectory came from a simulation.
    """

    times: np.ndarray
    states: np.ndarray
    kappa_p: np.ndarray
    kappa_c: np.ndarray
    model: object
    resample_fn: object = field(default=None, repr=False)
    events: list = field(default_factory=list)
    running_integral: np.ndarray | None = None

    @property
    def layout(self):
        return self.model.layout

    @property
    def final_state(self) -> np.ndarray:
        return self.states[-1]

    @property
    def final_time(self) -> float:
        return float(self.times[-1])

    def driver_positions(self) -> np.ndarray:
        """(n, M, 2) array."""
        return self.layout.driver_positions(self.states)

    def evader_positions(self) -> np.ndarray:
        """(n, N, 2) array."""
        return self.layout.evader_positions(self.states)

    def barycenter(self) -> np.ndarray:
        """(n, 2) array: the evaders' barycenter u_ec."""
        return self.evader_positions().mean(axis=1)

    def herd_diameter(self) -> np.ndarray:
        """(n,) array: max_i |u_ei - u_ec| (what the paper plots as the diameter)."""
        e = self.evader_positions()
        return np.max(np.linalg.norm(e - e.mean(axis=1, keepdims=True), axis=-1), axis=1)

    def driver_barycenter_distance(self) -> np.ndarray:
        """(n, M) array: |u_dj - u_ec|."""
        return np.linalg.norm(self.driver_positions() - self.barycenter()[:, None, :], axis=-1)

    def sample(self, times) -> "Trajectory":
        """The trajectory on another grid.

        Simulated trajectories are re-integrated exactly; others are interpolated
        linearly (states) and held piecewise constant (controls).
        """
        times = np.asarray(times, dtype=float)
        if self.resample_fn is not None:
            return self.resample_fn(times)
        states = np.column_stack([np.interp(times, self.times, self.states[:, k]) for k in range(self.states.shape[1])])
        idx = np.clip(np.searchsorted(self.times, times, side="right") - 1, 0, len(self.times) - 1)
        return Trajectory(times, states, self.kappa_p[idx], self.kappa_c[idx], self.model)

    def running_cost(self) -> float:
        """(1/M) sum_j int kappa_c_j^2 dt, the paper's "running cost".

        Exact (integrated alongside the state) for simulated trajectories, feedback
        included; otherwise from the piecewise-constant control rows.
        """
        if self.running_integral is not None:
            return float(self.running_integral[-1])
        dt = np.diff(self.times)
        return float(np.sum(dt[:, None] * self.kappa_c[:-1] ** 2) / self.model.n_drivers)

    def write_csv(self, path) -> None:
        write_trajectory_csv(path, self.layout, self.times, self.states, self.kappa_p, self.kappa_c)
